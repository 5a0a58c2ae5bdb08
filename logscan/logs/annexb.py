"""Keyframes and lost reference frames, read from the bitstream of a video packet.

H.264 and H.265 packets are Annex B: NAL units after ``00 00 01`` start codes.
A packet is a keyframe (a point the decoder can start from) when it holds an
H.264 IDR slice (NAL type 5) or an H.265 IRAP picture (types 16-21); the
parameter sets a decoder needs first are H.264 SPS/PPS (7/8) and H.265
VPS/SPS/PPS (32-34). VP9 keyframes are read from the frame's uncompressed header,
AV1 ones from a sequence header OBU followed by a key frame. For H.264 the slice
header's ``frame_num`` also tells when a reference frame went missing (a lost
packet): :class:`FrameNumCheck`. Pure Python on bytes; no decoder.
"""

from __future__ import annotations

from collections.abc import Iterator

#: NAL unit types that start a decodable picture, and the parameter sets, per codec.
H264_IDR = 5
H264_PARAMS = frozenset({7, 8})
H265_IRAP = frozenset(range(16, 22))
H265_PARAMS = frozenset({32, 33, 34})


def nal_units(data: bytes) -> Iterator[tuple[int, int]]:
    """``(start, end)`` of each NAL unit's bytes (after its start code) in an Annex B packet."""
    n = len(data)
    i = data.find(b"\x00\x00\x01")
    while i >= 0:
        start = i + 3
        j = data.find(b"\x00\x00\x01", start)
        end = n if j < 0 else j
        if j >= 0 and end > start and data[end - 1] == 0:  # a 4-byte start code follows
            end -= 1
        if end > start:
            yield start, end
        i = j


def nal_types(data: bytes, codec: str) -> list[int]:
    """The NAL unit types of an Annex B packet (``codec`` ``h264`` or ``h265``)."""
    if codec == "h264":
        return [data[s] & 0x1F for s, _ in nal_units(data)]
    return [(data[s] >> 1) & 0x3F for s, _ in nal_units(data)]


def is_keyframe(data: bytes, codec: str) -> bool:
    """Whether a packet starts a picture the decoder can decode without earlier packets."""
    if codec == "h264":
        return H264_IDR in nal_types(data, codec)
    if codec == "h265":
        return any(t in H265_IRAP for t in nal_types(data, codec))
    if codec == "vp9":
        return _vp9_key(data)
    if codec == "av1":
        return _av1_key(data)
    return False


def parameter_sets(data: bytes, codec: str) -> list[bytes]:
    """The parameter-set NAL units of a packet, each with a 4-byte start code."""
    if codec not in ("h264", "h265"):
        return []
    want = H264_PARAMS if codec == "h264" else H265_PARAMS
    out = []
    for s, e in nal_units(data):
        t = data[s] & 0x1F if codec == "h264" else (data[s] >> 1) & 0x3F
        if t in want:
            out.append(b"\x00\x00\x00\x01" + data[s:e])
    return out


def _vp9_key(data: bytes) -> bool:
    """VP9 uncompressed header: frame_marker, profile, show_existing_frame, frame_type."""
    if not data:
        return False
    b = data[0]
    if b >> 6 != 2:  # frame_marker
        return False
    profile = ((b >> 5) & 1) | (((b >> 4) & 1) << 1)
    bit = 3 if profile < 3 else 2  # profile 3 has a reserved zero bit
    if (b >> bit) & 1:  # show_existing_frame
        return False
    return not (b >> (bit - 1)) & 1  # frame_type 0 = KEY_FRAME


def _leb128(data: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while i < len(data):
        byte = data[i]
        i += 1
        value |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return value, i
        shift += 7
    raise ValueError("truncated leb128")


def _av1_key(data: bytes) -> bool:
    """A temporal unit with a sequence header OBU and a frame (header) OBU of a key frame."""
    i, seq = 0, False
    try:
        while i < len(data):
            head = data[i]
            typ, ext, has_size = (head >> 3) & 0xF, (head >> 2) & 1, (head >> 1) & 1
            i += 1 + ext
            size, i = _leb128(data, i) if has_size else (len(data) - i, i)
            if typ == 1:
                seq = True
            elif typ in (3, 6) and seq and i < len(data):
                # frame header: show_existing_frame (1 bit), frame_type (2 bits) when the
                # sequence header does not say reduced_still_picture_header
                b = data[i]
                return not b >> 7 and (b >> 5) & 3 == 0
            i += size
    except ValueError:
        return False
    return False


class _Bits:
    """An RBSP bit reader (emulation-prevention bytes removed) with exp-Golomb codes."""

    def __init__(self, nal: bytes) -> None:
        self.data = nal.replace(b"\x00\x00\x03", b"\x00\x00")
        self.pos = 0

    def u(self, n: int) -> int:
        v = 0
        for _ in range(n):
            byte = self.pos >> 3
            if byte >= len(self.data):
                raise ValueError("NAL unit ends inside a field")
            v = (v << 1) | ((self.data[byte] >> (7 - (self.pos & 7))) & 1)
            self.pos += 1
        return v

    def ue(self) -> int:
        zeros = 0
        while self.u(1) == 0:
            zeros += 1
            if zeros > 31:
                raise ValueError("exp-Golomb code too long")
        return (1 << zeros) - 1 + self.u(zeros)

    def se(self) -> int:
        k = self.ue()
        return (k + 1) // 2 if k & 1 else -(k // 2)


_HIGH_PROFILES = frozenset({100, 110, 122, 244, 44, 83, 86, 118, 128, 138, 139, 134, 135})


def _h264_sps(rbsp: bytes) -> tuple[int, int, bool]:
    """``(sps_id, log2_max_frame_num, separate_colour_plane)`` of an H.264 SPS NAL unit."""
    b = _Bits(rbsp[1:])
    profile = b.u(8)
    b.u(16)  # constraint flags, level
    sps_id = b.ue()
    separate = False
    if profile in _HIGH_PROFILES:
        chroma = b.ue()
        if chroma == 3:
            separate = bool(b.u(1))
        b.ue()  # bit depths
        b.ue()
        b.u(1)
        if b.u(1):  # seq_scaling_matrix_present_flag
            for k in range(8 if chroma != 3 else 12):
                if b.u(1):
                    last = nxt = 8
                    for _ in range(16 if k < 6 else 64):
                        if nxt:
                            nxt = (last + b.se() + 256) % 256
                        last = nxt or last
    return sps_id, b.ue() + 4, separate


class FrameNumCheck:
    """Tells when an H.264 reference frame is missing between two packets (a lost packet).

    ``frame_num`` counts reference pictures modulo ``MaxFrameNum``: after a reference
    picture with ``frame_num = f`` the next picture has ``f`` (after a non-reference one)
    or ``f + 1``; anything else means reference frames were lost. Reset at each IDR.
    """

    def __init__(self) -> None:
        self._sps: dict[int, tuple[int, bool]] = {}
        self._pps: dict[int, int] = {}
        self._prev: int | None = None  # frame_num of the previous reference picture
        self._max = 0

    def reset(self) -> None:
        self._prev = None

    def gap(self, data: bytes) -> str | None:
        """Feed one packet; a one-line cause where frames before it are missing, else None."""
        try:
            return self._gap(data)
        except (ValueError, KeyError, IndexError):
            return None  # a header we cannot read: the decoder will judge the packet

    def _gap(self, data: bytes) -> str | None:
        for s, e in nal_units(data):
            nal = data[s:e]
            typ, ref = nal[0] & 0x1F, (nal[0] >> 5) & 3
            if typ == 7:
                sps_id, bits, sep = _h264_sps(nal)
                self._sps[sps_id] = (bits, sep)
            elif typ == 8:
                b = _Bits(nal[1:])
                pps_id = b.ue()
                self._pps[pps_id] = b.ue()
            elif typ in (1, 5):
                b = _Bits(nal[1:])
                b.ue()  # first_mb_in_slice
                b.ue()  # slice_type
                bits, sep = self._sps[self._pps[b.ue()]]
                if sep:
                    b.u(2)
                fn = b.u(bits)
                self._max = 1 << bits
                prev = self._prev
                if typ == 5:
                    self._prev = 0
                    return None
                if ref:
                    self._prev = fn
                if prev is not None and fn not in (prev, (prev + 1) % self._max):
                    lost = (fn - prev - 1) % self._max
                    return f"{lost} reference frame(s) lost before it (frame_num {prev} -> {fn})"
                return None
        return None


__all__ = [
    "H264_IDR",
    "H264_PARAMS",
    "H265_IRAP",
    "H265_PARAMS",
    "FrameNumCheck",
    "is_keyframe",
    "nal_types",
    "nal_units",
    "parameter_sets",
]
