"""annvs_vision: the camera half of the loop, ROS-free (numpy in, numpy out).

``camera`` (CentralCamera: project_point, visjac_p), ``target`` (8-point box, motion),
``epipolar`` (fundamental matrix, epipoles, 8-point estimate), ``lens`` (distortion),
``render`` (the discs in perspective, blobs), ``detection`` (the dots of an image and their
pose), ``image_features`` (features from a camera's images), ``image`` (encodings), ``scene``
(all of it per frame); ``node`` is the ``annvs-camera`` ROS 2 shell, ``features_node`` the
``annvs-features`` one.
"""
