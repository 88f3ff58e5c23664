# The default fiducial target (annvs_vision.fiducials.DEFAULT): two 8 cm AprilTag 36h11 tags on
# the two faces of a roof 60 degrees apart, its ridge towards the camera, 2 cm either way along
# the ridge (side by side, the 8 corners would leave the 8-point estimate of F undetermined).
# size: the side of a tag's black square (m); pose: the tag's frame in the target frame, x y z
# (m) roll pitch yaw (rad): the tag in its xy plane, its printed face seen from -z, x to its
# right, y down.
family: apriltag_36h11
tags:
  - {id: 0, size: 0.08, pose: [-0.05, -0.02, 0.02, 0.0, 0.5235987755982988, 0.0]}
  - {id: 1, size: 0.08, pose: [0.05, 0.02, 0.02, 0.0, -0.5235987755982988, 0.0]}
