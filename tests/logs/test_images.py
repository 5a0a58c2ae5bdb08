"""Image decoding: every raw encoding, compressed formats, foxglove JSON, corrupt data."""

from __future__ import annotations

import base64
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from logscan.errors import DecodeError
from logscan.logs import decode_image
from logscan.logs.images import decode_raw

RNG = np.random.default_rng(3)
RGB = RNG.integers(0, 256, size=(6, 8, 3), dtype=np.uint8)


def _raw(
    encoding: str, data: bytes | np.ndarray, step: int, w: int = 8, h: int = 6
) -> SimpleNamespace:
    return SimpleNamespace(
        header=None, height=h, width=w, encoding=encoding, is_bigendian=0, step=step, data=data
    )


@pytest.mark.parametrize(
    ("encoding", "pixels"),
    [
        ("rgb8", RGB),
        ("bgr8", RGB[:, :, ::-1]),
        ("rgba8", np.dstack([RGB, np.full(RGB.shape[:2], 255, np.uint8)])),
        ("bgra8", np.dstack([RGB[:, :, ::-1], np.zeros(RGB.shape[:2], np.uint8)])),
    ],
)
def test_decode_image_colour_encodings_give_rgb(encoding: str, pixels: np.ndarray) -> None:
    flat = np.ascontiguousarray(pixels).reshape(-1)
    out = decode_image(_raw(encoding, flat, 8 * pixels.shape[2]))
    assert out.image.dtype == np.uint8 and np.array_equal(out.image, RGB)
    assert out.encoded is None


def test_decode_image_mono_encodings_and_row_padding() -> None:
    grey = RGB[:, :, 0]
    padded = np.zeros((6, 12), np.uint8)
    padded[:, :8] = grey
    out = decode_image(_raw("mono8", padded.reshape(-1), 12)).image
    assert np.array_equal(out, np.dstack([grey] * 3))
    g16 = grey.astype(np.uint16) * 256 + 77
    out16 = decode_image(_raw("mono16", g16.astype("<u2").tobytes(), 16)).image
    assert np.array_equal(out16[:, :, 1], grey)
    big = SimpleNamespace(
        height=6,
        width=8,
        encoding="mono16",
        is_bigendian=1,
        step=16,
        data=g16.astype(">u2").tobytes(),
    )
    assert np.array_equal(decode_image(big).image[:, :, 2], grey)


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_decode_image_bayer_patterns_recover_flat_colour(pattern: str) -> None:
    colour = {"r": 200, "g": 120, "b": 40}
    mosaic = np.zeros((8, 8), np.uint8)
    for dy in (0, 1):
        for dx in (0, 1):
            mosaic[dy::2, dx::2] = colour[pattern[2 * dy + dx]]
    img = decode_image(_raw(f"bayer_{pattern}8", mosaic.reshape(-1), 8, w=8, h=8)).image
    assert np.abs(img[2:6, 2:6].astype(int) - [200, 120, 40]).max() <= 2


@pytest.mark.parametrize(
    "fmt", ["jpeg", "png", "bgr8; jpeg compressed bgr8", "rgb8; png compressed", ""]
)
def test_decode_image_compressed_formats(fmt: str) -> None:
    ext = ".png" if "png" in fmt else ".jpg"
    ok, buf = cv2.imencode(ext, cv2.cvtColor(RGB, cv2.COLOR_RGB2BGR))
    assert ok
    out = decode_image(SimpleNamespace(header=None, format=fmt, data=buf.tobytes()))
    assert out.encoded == buf.tobytes() and out.encoded_format == ext.strip(".").replace(
        "jpg", "jpeg"
    )
    expected = (
        RGB
        if ext == ".png"
        else cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    )
    assert np.array_equal(out.image, expected)


def test_decode_image_foxglove_json_base64_and_numpy_data() -> None:
    _, buf = cv2.imencode(".png", cv2.cvtColor(RGB, cv2.COLOR_RGB2BGR))
    msg = SimpleNamespace(
        timestamp=None, format="png", data=base64.b64encode(buf.tobytes()).decode()
    )
    assert np.array_equal(decode_image(msg, "foxglove.CompressedImage").image, RGB)
    raw = SimpleNamespace(
        width=8, height=6, encoding="rgb8", step=24, data=base64.b64encode(RGB.tobytes()).decode()
    )
    assert np.array_equal(decode_image(raw, "foxglove.RawImage").image, RGB)
    arr = SimpleNamespace(format="png", data=np.frombuffer(buf.tobytes(), np.uint8))
    assert np.array_equal(decode_image(arr).image, RGB)


def test_decode_image_corrupt_or_unknown_raises_decode_error() -> None:
    with pytest.raises(DecodeError, match="corrupt jpeg"):
        decode_image(SimpleNamespace(format="jpeg", data=b"\xff\xd8\xff\xe0nonsense"))
    with pytest.raises(DecodeError, match="unsupported compressed image format 'webp'"):
        decode_image(SimpleNamespace(format="webp", data=b"RIFF...."))
    with pytest.raises(DecodeError, match="unsupported image encoding 'yuv422'"):
        decode_image(_raw("yuv422", b"\x00" * 96, 16))
    with pytest.raises(DecodeError, match="too short"):
        decode_raw(b"\x00" * 10, 8, 6, "rgb8", 24)
    with pytest.raises(DecodeError, match="not an image"):
        decode_image(SimpleNamespace(data="hello"), "std_msgs/msg/String")


def test_decode_compressed_damaged_jpeg_is_corrupt_and_libjpeg_is_captured(
    capfd: pytest.CaptureFixture[str],
) -> None:
    from logscan.logs.images import decode_compressed

    img = np.random.default_rng(1).integers(0, 255, (96, 128, 3), dtype=np.uint8)
    blob = bytearray(cv2.imencode(".jpg", img)[1].tobytes())
    mid = len(blob) // 2
    blob[mid : mid + 20] = b"\xff\xd0" * 10  # libjpeg still returns pixels, with a warning
    assert cv2.imdecode(np.frombuffer(bytes(blob), np.uint8), cv2.IMREAD_COLOR) is not None
    capfd.readouterr()
    with pytest.raises(DecodeError, match=r"corrupt jpeg image.*Corrupt JPEG data"):
        decode_compressed(bytes(blob))
    assert decode_compressed(bytes(cv2.imencode(".jpg", img)[1])).image.shape == (96, 128, 3)
    assert "Corrupt JPEG" not in capfd.readouterr().err


def _damaged(blobs: list[bytes], n: int, seed: int) -> list[bytes]:
    """``n`` copies of the blobs with random damage: flipped bits, truncation, inserted,
    zeroed and repeated bytes (the kinds a failing disk or a dropped packet leaves)."""
    import random

    rnd = random.Random(seed)
    out = []
    for _ in range(n):
        b = bytearray(rnd.choice(blobs))
        kind, size = rnd.randrange(5), len(b)
        at = rnd.randrange(size)
        if kind == 0:
            for _ in range(rnd.randint(1, 5)):
                b[rnd.randrange(size)] ^= 1 << rnd.randrange(8)
        elif kind == 1:
            b = b[: max(2, at)]
        elif kind == 2:
            b[at:at] = bytes(rnd.randrange(256) for _ in range(rnd.randint(1, 20)))
        elif kind == 3:
            span = len(b[at : at + rnd.randint(1, 200)])
            b[at : at + span] = bytes(span)
        else:
            b[at:at] = b[at : at + rnd.randint(1, 200)]
        out.append(bytes(b))
    return out


def _verdict(fn: object, blob: bytes) -> str:
    try:
        fn(blob)  # type: ignore[operator]
    except DecodeError:
        return "corrupt"
    return "ok"


def test_check_compressed_says_corrupt_exactly_where_the_full_decode_does() -> None:
    from logscan.logs.images import check_compressed, decode_compressed

    rng = np.random.default_rng(5)
    scene = cv2.GaussianBlur(rng.integers(0, 255, (120, 160, 3), dtype=np.uint8), (5, 5), 0)
    blobs = [
        cv2.imencode(".jpg", scene)[1].tobytes(),
        cv2.imencode(".jpg", scene, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])[1].tobytes(),
        cv2.imencode(".jpg", scene[:, :, 0])[1].tobytes(),
        cv2.imencode(
            ".jpg",
            scene,
            [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444],
        )[1].tobytes(),
    ]
    cases = blobs + _damaged(blobs, 400, seed=11)
    full = [_verdict(decode_compressed, b) for b in cases]
    cheap = [_verdict(check_compressed, b) for b in cases]
    assert cheap == full
    assert 100 < full.count("corrupt") < 390  # both verdicts occur, often
    assert all(v == "ok" for v in cheap[: len(blobs)])
    data, kind = check_compressed(blobs[0])
    assert kind == "jpeg" and data == blobs[0]


def test_compressed_depth_payload_is_the_png_stream_without_its_depth_header() -> None:
    from logscan.logs.images import check_compressed, decode_compressed, image_file_bytes

    depth = (np.arange(48, dtype=np.uint16).reshape(6, 8) * 1000).astype(np.uint16)
    png = cv2.imencode(".png", depth)[1].tobytes()
    blob = b"\x00" * 12 + png  # compressedDepth: a 12-byte depth-quantisation header first
    assert decode_compressed(blob, "16UC1; compressedDepth png").encoded == png
    assert check_compressed(blob, "16UC1; compressedDepth png") == (png, "png")
    msg = SimpleNamespace(format="16UC1; compressedDepth png", data=blob)
    assert image_file_bytes(msg) == (png, "png")
    again = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(again, depth)


def test_image_file_bytes_of_a_raw_image_is_a_lossless_png_of_its_pixels() -> None:
    from logscan.logs.images import image_file_bytes

    data, kind = image_file_bytes(
        _raw("bgr8", np.ascontiguousarray(RGB[:, :, ::-1]).reshape(-1), 24)
    )
    assert kind == "png" and data.startswith(b"\x89PNG")
    back = cv2.cvtColor(
        cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB
    )
    assert np.array_equal(back, RGB)
    with pytest.raises(DecodeError, match="too short"):
        image_file_bytes(_raw("rgb8", b"\x00" * 10, 24))
    with pytest.raises(DecodeError, match="not an image"):
        image_file_bytes(SimpleNamespace(data="hello"), "std_msgs/msg/String")
