"""A small OpenEXR reader (standard library and numpy): scanline files, single- or
multi-part (as Blender writes multilayer EXRs: one part per pass), HALF, FLOAT or UINT
channels, compression NONE, RLE, ZIPS or ZIP. Enough to read back what Blender writes
for the tests and `build.py render`, without an OpenEXR dependency."""

import struct
import zlib
from pathlib import Path

import numpy as np

MAGIC = 20000630
_PIXEL_TYPES = {0: np.dtype("<u4"), 1: np.dtype("<f2"), 2: np.dtype("<f4")}
_COMPRESSIONS = {0: ("NONE", 1), 1: ("RLE", 1), 2: ("ZIPS", 1), 3: ("ZIP", 16)}
_MULTIPART = 0x1000
_TILED = 0x200
_DEEP = 0x800


class ExrError(ValueError):
    pass


def _read_cstring(data, pos):
    end = data.index(b"\0", pos)
    return data[pos:end].decode("latin-1"), end + 1


def _parse_channels(value):
    channels, pos = [], 0
    while value[pos] != 0:
        name, pos = _read_cstring(value, pos)
        pixel_type, _linear, x_sampling, y_sampling = struct.unpack_from("<iB3xii", value, pos)
        pos += 16
        if (x_sampling, y_sampling) != (1, 1):
            raise ExrError(f"channel '{name}': subsampled channels are not supported")
        if pixel_type not in _PIXEL_TYPES:
            raise ExrError(f"channel '{name}': unknown pixel type {pixel_type}")
        channels.append((name, _PIXEL_TYPES[pixel_type]))
    return channels


def _parse_header(data, pos):
    header = {}
    while data[pos] != 0:
        name, pos = _read_cstring(data, pos)
        kind, pos = _read_cstring(data, pos)
        (size,) = struct.unpack_from("<i", data, pos)
        pos += 4
        value = data[pos : pos + size]
        pos += size
        if kind == "chlist":
            header[name] = _parse_channels(value)
        elif kind == "box2i":
            header[name] = struct.unpack("<4i", value)
        elif kind in ("compression", "lineOrder"):
            header[name] = value[0]
        elif kind == "int":
            header[name] = struct.unpack("<i", value)[0]
        elif kind == "string":
            header[name] = value.decode("utf-8", "replace")
        else:
            header[name] = value
    return header, pos + 1


def _undo_rle(raw):
    out, pos = bytearray(), 0
    while pos < len(raw):
        count = struct.unpack_from("<b", raw, pos)[0]
        pos += 1
        if count < 0:
            out += raw[pos : pos - count]
            pos -= count
        else:
            out += raw[pos : pos + 1] * (count + 1)
            pos += 1
    return _undo_zip_bytes(bytes(out))


def _undo_zip_bytes(raw):
    """Undoes the predictor (differences + 128 of consecutive bytes) and the interleave
    (even bytes first, then odd) that ZIP and RLE compression apply."""
    t = np.frombuffer(raw, np.uint8).astype(np.int64)
    if t.size:
        t = np.concatenate(([t[0]], t[1:] - 128))
        t = np.cumsum(t) & 0xFF
    t = t.astype(np.uint8)
    half = (t.size + 1) // 2
    out = np.empty_like(t)
    out[0::2] = t[:half]
    out[1::2] = t[half:]
    return out.tobytes()


def _decompress(compression, data, expected):
    if len(data) == expected or compression == 0:
        return data  # stored as is when compressing would not make it smaller
    if compression in (2, 3):
        return _undo_zip_bytes(zlib.decompress(data))
    if compression == 1:
        return _undo_rle(data)
    raise ExrError(f"compression {compression} is not supported")


def read_exr(path):
    """All channels of an EXR file: {channel name: float32 array (height, width)}, rows
    top-down as stored (Blender's pixel rows are bottom-up: flip to compare). A multilayer
    file's channels are named 'Layer.Pass.Channel', e.g. 'ViewLayer.Depth.Z'."""
    data = Path(path).read_bytes()
    magic, version = struct.unpack_from("<ii", data, 0)
    if magic != MAGIC:
        raise ExrError(f"{path}: not an OpenEXR file")
    if version & (_TILED | _DEEP):
        raise ExrError(f"{path}: tiled and deep files are not supported")
    pos = 8
    headers = []
    if version & _MULTIPART:
        while data[pos] != 0:
            header, pos = _parse_header(data, pos)
            headers.append(header)
        pos += 1
    else:
        header, pos = _parse_header(data, pos)
        headers.append(header)
    tables = []
    for header in headers:
        x0, y0, x1, y1 = header["dataWindow"]
        name, lines = _COMPRESSIONS.get(header["compression"], (None, 0))
        if name is None:
            raise ExrError(f"{path}: compression {header['compression']} is not supported")
        chunks = header.get("chunkCount", (y1 - y0 + lines) // lines)
        tables.append(struct.unpack_from(f"<{chunks}Q", data, pos))
        pos += 8 * chunks
    out = {}
    for part, (header, offsets) in enumerate(zip(headers, tables, strict=True)):
        x0, y0, x1, y1 = header["dataWindow"]
        width, height = x1 - x0 + 1, y1 - y0 + 1
        channels = header["channels"]
        planes = {name: np.zeros((height, width), np.float32) for name, _ in channels}
        lines = _COMPRESSIONS[header["compression"]][1]
        row_bytes = sum(width * dtype.itemsize for _, dtype in channels)
        for offset in offsets:
            at = offset
            if version & _MULTIPART:
                (chunk_part,) = struct.unpack_from("<i", data, at)
                at += 4
                if chunk_part != part:
                    raise ExrError(f"{path}: chunk of part {chunk_part} in the table of part {part}")
            y, size = struct.unpack_from("<ii", data, at)
            at += 8
            rows = min(lines, y1 - y + 1)
            block = _decompress(header["compression"], data[at : at + size], rows * row_bytes)
            cursor = 0
            for r in range(rows):
                for name, dtype in channels:
                    n = width * dtype.itemsize
                    planes[name][y - y0 + r] = np.frombuffer(block, dtype, width, cursor)
                    cursor += n
        out.update(planes)
    return out


def read_pass(channels, layer, name, chan_ids):
    """One pass of a multilayer file as (height, width, len(chan_ids)), e.g.
    read_pass(read_exr(path), 'ViewLayer', 'Normal', 'XYZ')."""
    return np.stack([channels[f"{layer}.{name}.{c}"] for c in chan_ids], axis=-1)
