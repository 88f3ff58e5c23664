"""The one feature-frame type along the loop: camera -> conversion -> servo -> law."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Features(NamedTuple):
    """Image features of N target points: ``uv`` 2xN pixels (NaN behind the camera), ``depth``
    N metres along the optical axis, ``visible`` N bool (in front of the camera and in the
    image)."""

    uv: np.ndarray
    depth: np.ndarray
    visible: np.ndarray
