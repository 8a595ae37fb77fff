"""The JPEG frames of a camera: what the Udacity simulator sends over its socket and what a recording stores.

The embedded simulator's camera delivers the same (`CameraFrame.of`): each rendered image is encoded once at
`QUALITY` and decoded again before any model sees it, and the frame keeps its bytes, which a recording writes as
they are. So a monitor online scores the very pixels that scoring the recording offline decodes.

JPEG data is decoded by simplejpeg (libjpeg-turbo with the accurate integer DCT and smooth chroma upsampling,
Pillow's own settings: the same pixels in about 60% of the time); anything else goes through Pillow.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import simplejpeg
from PIL import Image

#: The marker every JPEG file starts with (start of image).
SOI = b"\xff\xd8"
#: JPEG quality of the camera and of recordings (Unity's default, which the Udacity simulator uses, is 75; 90
#: keeps the recordings of earlier versions' quality).
QUALITY = 90


def encode_jpeg(image: np.ndarray, quality: int = QUALITY) -> bytes:
    """Encode an RGB uint8 array as JPEG bytes."""
    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buffer, format="JPEG", quality=quality)
    return buffer.getvalue()


def decode_jpeg(data: bytes | io.BufferedIOBase | str | Path) -> np.ndarray:
    """Decode an image (bytes, a file object or a path) to an RGB uint8 array (H, W, 3): the one decoder of
    recordings and of the camera."""
    if isinstance(data, str | Path):
        data = Path(data).read_bytes()
    elif not isinstance(data, bytes | bytearray):
        data = data.read()
    if data[:2] == SOI:
        try:
            return simplejpeg.decode_jpeg(bytes(data), colorspace="RGB", fastdct=False, fastupsample=False)
        except ValueError:
            pass  # a JPEG that libjpeg-turbo's RGB output refuses (CMYK, say): Pillow converts it
    with Image.open(io.BytesIO(data)) as img:
        img.draft("RGB", img.size)
        return np.asarray(img.convert("RGB"))


class CameraFrame(np.ndarray):
    """An RGB uint8 frame decoded from JPEG bytes, which it keeps (`jpeg`); a view or copy of it does not."""

    jpeg: bytes | None

    @classmethod
    def of(cls, image: np.ndarray, quality: int = QUALITY) -> CameraFrame:
        """The frame a JPEG camera delivers of a rendered `image`: encoded once, decoded, the bytes kept."""
        return cls.from_jpeg(encode_jpeg(image, quality))

    @classmethod
    def from_jpeg(cls, data: bytes) -> CameraFrame:
        """The frame of JPEG bytes a camera delivered (a recording's image): decoded, the bytes kept."""
        frame = decode_jpeg(data).view(cls)
        frame.jpeg = bytes(data)
        return frame

    def __array_finalize__(self, obj: object) -> None:
        self.jpeg = None  # a view or a result of arithmetic is not the encoded image any more


def jpeg_bytes(image: np.ndarray, quality: int = QUALITY) -> bytes:
    """The JPEG bytes of a frame: a camera frame's own, else a fresh encoding."""
    data = getattr(image, "jpeg", None)
    return data if data is not None else encode_jpeg(image, quality)
