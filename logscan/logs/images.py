"""Turn any camera message into one ``uint8`` RGB ``(H, W, 3)`` array.

Handles ``sensor_msgs/Image`` (rgb8, bgr8, rgba8, bgra8, mono8, mono16, bayer_*),
``sensor_msgs/CompressedImage`` (JPEG/PNG, also ``"bgr8; jpeg compressed bgr8"``
style formats), and ``foxglove.CompressedImage`` / ``foxglove.RawImage`` from
protobuf or JSON (base64 ``data``). The compressed container is recognised by its
magic bytes first, the format string second, so mislabelled streams still decode.
"""

from __future__ import annotations

import base64
import os
import tempfile
import threading
from collections.abc import Callable
from typing import Any, NamedTuple, TypeVar

import cv2
import numpy as np

from logscan.errors import DecodeError

T = TypeVar("T")

_JPEG = b"\xff\xd8"
_PNG = b"\x89PNG\r\n\x1a\n"

#: ROS Bayer pattern -> OpenCV demosaic code (OpenCV names the pattern one pixel shifted).
_BAYER = {
    "bayer_rggb8": cv2.COLOR_BayerBG2RGB,
    "bayer_bggr8": cv2.COLOR_BayerRG2RGB,
    "bayer_gbrg8": cv2.COLOR_BayerGR2RGB,
    "bayer_grbg8": cv2.COLOR_BayerGB2RGB,
}
_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8uc1": 1, "8uc3": 3}


class DecodedImage(NamedTuple):
    """An RGB image plus the original compressed bytes when there were any."""

    image: np.ndarray
    encoded: bytes | None
    encoded_format: str | None


def _as_bytes(data: Any) -> bytes:
    if isinstance(data, str):  # foxglove JSON: base64 text
        return base64.b64decode(data)
    if isinstance(data, np.ndarray):
        return data.tobytes()
    if isinstance(data, list):
        return bytes(data)
    return bytes(data)


def _container(blob: bytes, fmt: str) -> tuple[str, int]:
    """Return ``(kind, offset)`` of the compressed image inside ``blob``."""
    if blob.startswith(_JPEG):
        return "jpeg", 0
    if blob.startswith(_PNG):
        return "png", 0
    if blob[12:20] == _PNG:  # compressedDepth: 12-byte depth header, then PNG
        return "png", 12
    f = fmt.lower()
    if "jpeg" in f or "jpg" in f:
        return "jpeg", 0
    if "png" in f:
        return "png", 0
    raise DecodeError(f"unsupported compressed image format {fmt!r} (no JPEG/PNG signature)")


#: Openings of the messages libjpeg/libpng print for damaged data (decoding still "succeeds").
_CODEC_WARNINGS = (
    "Corrupt JPEG data",
    "Premature end of JPEG file",
    "Invalid SOS parameters",
    "Invalid JPEG file structure",
    "Bogus ",
    "Inconsistent progression",
    "Warning:",
    "libpng warning",
    "libpng error",
)
#: OpenCV's own log lines about a failed decode (the result is None then): swallowed too.
_CV_LOG = ("[ WARN:", "[ERROR:", "[ INFO:")
_FD_LOCK = threading.Lock()
_sink: int | None = None


def _sink_fd() -> int:
    global _sink
    if _sink is None:
        fd, name = tempfile.mkstemp(prefix=".logscan-codec-")
        os.unlink(name)
        _sink = fd
    return _sink


def _imdecode_quiet(buf: np.ndarray, flags: int) -> tuple[np.ndarray | None, list[str]]:
    """``cv2.imdecode`` with the C library's stderr messages captured, not printed.

    fd 2 points at a private file for the duration of the call; what other threads
    wrote meanwhile is passed on to the real stderr afterwards.
    """
    with _FD_LOCK:
        sink = _sink_fd()
        try:
            saved = os.dup(2)
        except OSError:  # no stderr at all: nothing to capture
            return cv2.imdecode(buf, flags), []
        try:
            os.dup2(sink, 2)
            try:
                img = cv2.imdecode(buf, flags)
            finally:
                os.dup2(saved, 2)
            size = os.fstat(sink).st_size
            text = os.pread(sink, size, 0).decode("utf-8", "replace") if size else ""
            if size:
                os.ftruncate(sink, 0)
                os.lseek(sink, 0, os.SEEK_SET)
        finally:
            os.close(saved)
    lines = text.splitlines(keepends=True)
    ours = [ln.strip() for ln in lines if ln.strip().startswith(_CODEC_WARNINGS)]
    other = [ln for ln in lines if not ln.strip().startswith(_CODEC_WARNINGS + _CV_LOG)]
    if "".join(other).strip():
        os.write(2, "".join(other).encode())
    return img, ours


def _checked_decode(blob: bytes, fmt: str, reduced: bool = False) -> tuple[np.ndarray, str, int]:
    """Decode the compressed image in ``blob``: the pixels, the container kind and the
    offset of the JPEG/PNG stream in ``blob``; damage the codec reports is a
    :class:`DecodeError`. ``reduced``: a JPEG at 1/8 scale in grey (the check only)."""
    kind, off = _container(blob, fmt)
    buf = np.frombuffer(blob, dtype=np.uint8, offset=off)
    if kind == "jpeg":
        flags = cv2.IMREAD_REDUCED_GRAYSCALE_8 if reduced else cv2.IMREAD_COLOR
    else:
        flags = cv2.IMREAD_UNCHANGED
    img, warnings = _imdecode_quiet(buf, flags) if len(buf) else (None, [])
    if warnings:
        raise DecodeError(f"corrupt {kind} image ({len(blob)} bytes): {warnings[0]}")
    if img is None:
        raise DecodeError(f"corrupt {kind} image ({len(blob)} bytes, format {fmt!r})")
    return img, kind, off


def decode_compressed(blob: bytes, fmt: str = "") -> DecodedImage:
    """Decode JPEG/PNG bytes to RGB; grey and 16-bit images are brought to 8-bit RGB.

    A frame the codec calls damaged (a libjpeg "Corrupt JPEG data" warning, even
    when it returns pixels) is a :class:`DecodeError` quoting the codec's words.
    ``encoded`` is the JPEG/PNG stream itself (a ``compressedDepth`` message's 12-byte
    depth header left out), so it can be written as an image file as it is.
    """
    img, kind, off = _checked_decode(blob, fmt)
    return DecodedImage(_to_rgb8(img, "bgr"), blob[off:] if off else blob, kind)


def check_compressed(blob: bytes, fmt: str = "") -> tuple[bytes, str]:
    """The JPEG/PNG stream in ``blob`` and its kind, after the codec read all of it.

    The same verdict as :func:`decode_compressed` at a third of its cost for JPEG:
    libjpeg decodes at 1/8 scale in grey, which still reads every entropy-coded block
    (where damage shows) but skips the inverse DCT at full size, the chroma upsampling
    and the colour conversion (on randomly damaged frames, flipped bits, truncations,
    inserted, zeroed and repeated bytes, both give the same verdicts:
    ``tests/logs/test_images.py``).
    A PNG is decoded in full: zlib has no cheaper pass.
    """
    _, kind, off = _checked_decode(blob, fmt, reduced=True)
    return (blob[off:] if off else blob), kind


def _to_rgb8(img: np.ndarray, order: str) -> np.ndarray:
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise DecodeError(f"unsupported pixel type {img.dtype}")
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    ch = img.shape[2]
    if ch == 1:
        return cv2.cvtColor(img[:, :, 0], cv2.COLOR_GRAY2RGB)
    if ch == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if order == "bgr" else np.ascontiguousarray(img)
    if ch == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB if order == "bgr" else cv2.COLOR_RGBA2RGB)
    raise DecodeError(f"unsupported channel count {ch}")


def decode_raw(
    data: Any, width: int, height: int, encoding: str, step: int = 0, bigendian: bool = False
) -> np.ndarray:
    """Decode an uncompressed ``sensor_msgs/Image``-style buffer to RGB."""
    enc = encoding.lower()
    blob = _as_bytes(data)
    if width <= 0 or height <= 0:
        raise DecodeError(f"bad image size {width}x{height}")
    if enc in ("mono16", "16uc1"):
        bpp, ch = 2, 1
    elif enc in _CHANNELS or enc in _BAYER:
        bpp = ch = _CHANNELS.get(enc, 1)
    else:
        raise DecodeError(f"unsupported image encoding {encoding!r}")
    row = width * bpp
    step = step or row
    if step < row or len(blob) < step * (height - 1) + row:
        raise DecodeError(
            f"image data too short: {len(blob)} bytes for {width}x{height} {encoding}"
        )
    if len(blob) < step * height:  # last row may omit its padding
        blob = blob + bytes(step * height - len(blob))
    rows = np.frombuffer(blob, dtype=np.uint8, count=step * height)
    pix = rows.reshape(height, step)[:, :row]
    if bpp == 2:
        dtype = np.dtype(">u2" if bigendian else "<u2")
        img16 = np.ascontiguousarray(pix).view(dtype).reshape(height, width).astype(np.uint16)
        return _to_rgb8(img16, "rgb")
    img = np.ascontiguousarray(pix).reshape(height, width, ch)
    if enc in _BAYER:
        return cv2.cvtColor(img[:, :, 0], _BAYER[enc])
    order = "bgr" if enc.startswith("bgr") or enc == "8uc3" else "rgb"
    return _to_rgb8(img, order)


def _convert(
    msg: Any,
    msgtype: str,
    compressed: Callable[[bytes, str], T],
    raw: Callable[[np.ndarray], T],
) -> T:
    """``compressed(bytes, format)`` of a compressed camera message, ``raw(rgb)`` of a raw
    one; anything that does not decode is a :class:`DecodeError` (no file name: callers
    add it)."""
    try:
        if hasattr(msg, "format") and not hasattr(msg, "encoding"):
            return compressed(_as_bytes(msg.data), str(msg.format))
        if hasattr(msg, "encoding") and hasattr(msg, "width"):
            big = bool(getattr(msg, "is_bigendian", False))
            return raw(
                decode_raw(
                    msg.data, int(msg.width), int(msg.height), str(msg.encoding), int(msg.step), big
                )
            )
    except DecodeError:
        raise
    except (ValueError, TypeError, AttributeError, cv2.error) as err:
        raise DecodeError(f"cannot decode {msgtype or type(msg).__name__} image: {err}") from err
    raise DecodeError(f"{msgtype or type(msg).__name__!r} is not an image message")


def decode_image(msg: Any, msgtype: str = "") -> DecodedImage:
    """Decode any supported camera message object (attribute access) to RGB.

    Raises :class:`DecodeError` (without a file name; callers add it) when the
    message is corrupt or of an unknown encoding.
    """
    return _convert(msg, msgtype, decode_compressed, lambda rgb: DecodedImage(rgb, None, None))


def _png_file(rgb: np.ndarray) -> tuple[bytes, str]:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise DecodeError(f"cannot encode a {rgb.shape[1]}x{rgb.shape[0]} image as PNG")
    return buf.tobytes(), "png"


def image_file_bytes(msg: Any, msgtype: str = "") -> tuple[bytes, str]:
    """Any supported camera message as the bytes of an image file and its kind.

    A compressed image is its own JPEG/PNG stream, checked by :func:`check_compressed`
    (never decoded to full-size pixels); a raw image is decoded and written as a
    lossless PNG (RGB). The same frames are corrupt as for :func:`decode_image`.
    """
    return _convert(msg, msgtype, check_compressed, _png_file)


__all__ = [
    "DecodedImage",
    "check_compressed",
    "decode_compressed",
    "decode_image",
    "decode_raw",
    "image_file_bytes",
]
