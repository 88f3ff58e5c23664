"""An image message's pixels as the detector takes them: mono8 (OpenCV's conversions)."""

from __future__ import annotations

import cv2
import numpy as np

TO_GREY = {"rgb8": cv2.COLOR_RGB2GRAY, "bgr8": cv2.COLOR_BGR2GRAY}


def mono8(img: np.ndarray, encoding: str) -> np.ndarray:
    """The mono8 image of a mono8, rgb8 or bgr8 one (``convert.image_from_cdr``)."""
    return img if encoding == "mono8" else cv2.cvtColor(img, TO_GREY[encoding])


def decompress(data: np.ndarray, fmt: str) -> np.ndarray:
    """The mono8 image of a CompressedImage's bytes (png, jpeg: whatever OpenCV decodes);
    ValueError when they do not decode."""
    img = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ValueError(f"CompressedImage ({fmt!r}, {data.size} bytes) does not decode")
    return img

