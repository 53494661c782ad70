"""PointCloud2 decoding by the message's own field table: driver layouts, endianness, padding, bad tables."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from croprl.deploy.pointcloud2 import CloudError, Field, decode, encode, xyz_ring

CODES = {"i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6, "f4": 7, "f8": 8}


def _message(fields, point_step, data, width, height=1, row_step=None, big_endian=False):
    return SimpleNamespace(
        height=height,
        width=width,
        fields=fields,
        point_step=point_step,
        row_step=point_step * width if row_step is None else row_step,
        is_bigendian=big_endian,
        data=data,
    )


def _scan(n=50, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(0, 5, size=(n, 3)).astype(np.float32), rng.integers(0, 16, n).astype(np.uint16)


@pytest.mark.parametrize("layout", ["velodyne", "velodyne-pcl"])
@pytest.mark.parametrize("big_endian", [False, True])
def test_velodyne_layouts_round_trip_exactly(layout, big_endian):
    xyz, ring = _scan()
    body = encode(
        xyz, ring, intensity=np.arange(50), time=np.linspace(0, 0.1, 50), layout=layout, big_endian=big_endian
    )
    assert body["point_step"] == {"velodyne": 22, "velodyne-pcl": 32}[layout]
    cloud = decode(SimpleNamespace(**body))
    got_xyz, got_ring = xyz_ring(cloud)
    np.testing.assert_array_equal(got_xyz, xyz)
    np.testing.assert_array_equal(got_ring, ring)
    np.testing.assert_array_equal(cloud["intensity"], np.arange(50, dtype=np.float32))


def test_rows_with_padding_and_float64_coordinates():
    # an organized cloud of 2 rows x 3 points, float64 coordinates, 4 bytes of padding per row
    fields = [Field("x", 0, 8), Field("y", 8, 8), Field("z", 16, 8), Field("ring", 26, 4)]
    dtype = np.dtype({"names": ["x", "y", "z", "ring"], "formats": ["<f8"] * 3 + ["<u2"], "offsets": [0, 8, 16, 26],
                      "itemsize": 28})  # fmt: skip
    rows = np.zeros((2, 3), dtype=dtype)
    rows["x"], rows["ring"] = np.arange(6).reshape(2, 3), 7
    data = b"".join(row.tobytes() + b"\xff" * 4 for row in rows)
    cloud = decode(_message(fields, 28, np.frombuffer(data, np.uint8), width=3, height=2, row_step=28 * 3 + 4))
    np.testing.assert_array_equal(cloud["x"], np.arange(6.0))
    assert (cloud["ring"] == 7).all()


@pytest.mark.parametrize(
    ("fields", "point_step", "data", "message"),
    [
        ([Field("x", 0, 7), Field("y", 4, 7)], 12, bytes(24), "no 'z' field"),
        ([Field("x", 0, 7), Field("y", 4, 7), Field("z", 8, 7)], 10, bytes(20), "runs past point_step"),
        ([Field("x", 0, 7), Field("y", 4, 7), Field("z", 8, 7), Field("i", 12, 9)], 16, bytes(32), "unknown datatype"),
        ([Field("x", 0, 7), Field("y", 4, 7), Field("z", 8, 2)], 12, bytes(24), "must be one float32 or float64"),
        ([Field("x", 0, 7), Field("y", 4, 7), Field("z", 8, 7)], 12, bytes(13), "truncated"),
        ([Field("x", 0, 7), Field("y", 2, 7), Field("z", 8, 7)], 12, bytes(24), "do not fit"),
    ],
)
def test_bad_field_tables_are_named(fields, point_step, data, message):
    with pytest.raises(CloudError, match=message):
        decode(_message(fields, point_step, np.frombuffer(data, np.uint8), width=2))


def test_an_empty_cloud_decodes_to_no_points():
    fields = [Field("x", 0, 7), Field("y", 4, 7), Field("z", 8, 7)]
    assert len(decode(_message(fields, 12, b"", width=0))) == 0


def test_not_a_message_is_a_cloud_error():
    with pytest.raises(CloudError, match="not a PointCloud2"):
        decode(object())


@st.composite
def layouts(draw):
    """A random but valid field table: x, y, z (float32 or float64), maybe ring, extra fields, gaps."""
    names = ["x", "y", "z"] + (["ring"] if draw(st.booleans()) else []) + ["extra"] * draw(st.integers(0, 2))
    names = [n if n != "extra" else f"extra{i}" for i, n in enumerate(names)]
    order = draw(st.permutations(names))
    coordinate = draw(st.sampled_from(["f4", "f8"]))
    fields, offset = [], 0
    for name in order:
        kind = coordinate if name in "xyz" else "u2" if name == "ring" else draw(st.sampled_from(list(CODES)))
        offset += draw(st.integers(0, 3))  # unaligned gaps, as drivers leave
        fields.append((name, offset, kind))
        offset += np.dtype(kind).itemsize
    point_step = offset + draw(st.integers(0, 8))
    return (
        fields,
        point_step,
        draw(st.booleans()),
        draw(st.integers(1, 3)),
        draw(st.integers(0, 20)),
        draw(st.integers(0, 5)),
    )


@settings(max_examples=150, deadline=None)
@given(layouts(), st.integers(0, 2**32 - 1))
def test_decoding_recovers_every_field_of_any_valid_layout(layout, seed):
    fields, point_step, big_endian, height, width, row_padding = layout
    order = ">" if big_endian else "<"
    dtype = np.dtype(
        {
            "names": [f[0] for f in fields],
            "formats": [order + f[2] for f in fields],
            "offsets": [f[1] for f in fields],
            "itemsize": point_step,
        }
    )
    rng = np.random.default_rng(seed)
    points = np.zeros((height, width), dtype=dtype)
    for name, _, kind in fields:
        if kind.startswith("f"):
            points[name] = rng.normal(0, 10, size=(height, width))
        else:
            info = np.iinfo(kind)
            points[name] = rng.integers(info.min, info.max, size=(height, width), endpoint=True)
    data = b"".join(row.tobytes() + bytes(row_padding) for row in points)
    message = _message(
        [Field(n, o, CODES[k]) for n, o, k in fields],
        point_step,
        np.frombuffer(data, np.uint8),
        width,
        height,
        row_step=point_step * width + row_padding,
        big_endian=big_endian,
    )
    cloud = decode(message)
    assert len(cloud) == height * width
    for name, _, _ in fields:
        np.testing.assert_array_equal(cloud[name], points[name].reshape(-1))
    xyz, ring = xyz_ring(cloud)
    np.testing.assert_array_equal(xyz[:, 0], points["x"].reshape(-1))
    assert (ring is None) == ("ring" not in dtype.names)
