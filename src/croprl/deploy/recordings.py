"""Recorded scans: rosbag2 (.db3 and .mcap) PointCloud2 topics via `rosbags`, and .pcd files via `pypcd4`.

`read_scans(path)` yields `Scan`s in recording order from a rosbag2 directory, a single .db3 or
.mcap file, a .pcd file or a directory of .pcd files (in name order, 0.1 s apart unless named by
stamp). `write_bag` records scans as a rosbag2 in a Velodyne driver's layout: how simulator scans
become a recording that `croprl replay` and the ROS 2 node read like a real one.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from croprl.deploy.pointcloud2 import CloudError, decode, encode

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"


class RecordingError(ValueError):
    """A recording that cannot be read: missing, truncated, corrupt, or without the topic asked for."""


@dataclass
class Scan:
    stamp: float  # s, the message header's stamp (pcd: from the file name or its order)
    cloud: np.ndarray  # structured points with the recording's own fields (x, y, z, and ring where recorded)
    frame_id: str = ""


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def _bag_paths(path: Path) -> Path:
    """rosbags reads a bag directory; a bare .db3 or .mcap is accepted when its metadata.yaml is beside it."""
    if path.is_file() and path.suffix in (".db3", ".mcap"):
        if not (path.parent / "metadata.yaml").is_file():
            raise RecordingError(f"{path} has no metadata.yaml beside it: pass the rosbag2 directory")
        return path.parent
    return path


def read_bag(path: str | Path, topic: str | None = None) -> Iterator[Scan]:
    from rosbags.highlevel import AnyReader

    path = _bag_paths(Path(path))
    try:
        reader = AnyReader([path], default_typestore=_typestore())
        reader.open()
    except Exception as error:  # rosbags raises several types for unreadable bags
        raise RecordingError(f"{path} is not a readable rosbag2 ({type(error).__name__}: {error})") from error
    try:
        clouds = [c for c in reader.connections if c.msgtype == POINTCLOUD2]
        chosen = [c for c in clouds if topic is None or c.topic == topic]
        if not chosen:
            have = ", ".join(sorted({c.topic for c in clouds})) or "none"
            raise RecordingError(f"{path} has no PointCloud2 topic {topic or ''} (PointCloud2 topics: {have})")
        if topic is None and len({c.topic for c in chosen}) > 1:
            raise RecordingError(
                f"{path} has several PointCloud2 topics ({', '.join(c.topic for c in chosen)}): pick one"
            )
        try:
            for connection, _, raw in reader.messages(connections=chosen):
                msg = reader.deserialize(raw, connection.msgtype)
                stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
                yield Scan(stamp=stamp, cloud=decode(msg), frame_id=msg.header.frame_id)
        except CloudError:
            raise
        except Exception as error:
            raise RecordingError(f"{path}: a message could not be read ({type(error).__name__}: {error})") from error
    finally:
        reader.close()


def read_pcd(path: str | Path, stamp: float = 0.0) -> Scan:
    import pypcd4

    try:
        pc = pypcd4.PointCloud.from_path(path)
        cloud = pc.numpy()
    except Exception as error:
        raise RecordingError(f"{path} is not a readable .pcd ({type(error).__name__}: {error})") from error
    fields = list(pc.fields)
    structured = np.zeros(len(cloud), dtype=[(name, pc.types[i]) for i, name in enumerate(fields)])
    for i, name in enumerate(fields):
        structured[name] = cloud[:, i]
    return Scan(stamp=stamp, cloud=structured)


def read_scans(path: str | Path, topic: str | None = None, period: float = 0.1) -> Iterator[Scan]:
    """Every scan of a recording: rosbag2 directory or file, .pcd file, or directory of .pcd files."""
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"recording {path} does not exist")
    if path.suffix == ".pcd":
        yield read_pcd(path)
        return
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        pcds = sorted(path.glob("*.pcd"))
        if not pcds:
            raise RecordingError(f"{path} is neither a rosbag2 (no metadata.yaml) nor a directory of .pcd files")
        for i, pcd in enumerate(pcds):
            yield read_pcd(pcd, stamp=i * period)
        return
    yield from read_bag(path, topic)


def write_bag(
    path: str | Path,
    scans: list[tuple[float, np.ndarray, np.ndarray]],
    topic: str = "/velodyne_points",
    frame_id: str = "velodyne",
    layout: str = "velodyne",
    storage: str = "mcap",
) -> Path:
    """Record (stamp s, xyz (N, 3), ring (N,)) scans as a rosbag2 (storage "mcap" or "sqlite3")."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = _typestore()
    PointCloud2, PointField = store.types[POINTCLOUD2], store.types["sensor_msgs/msg/PointField"]
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    path = Path(path)
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        connection = writer.add_connection(topic, POINTCLOUD2, typestore=store)
        for stamp, xyz, ring in scans:
            keep = np.isfinite(xyz).all(axis=1)  # the driver publishes returns only
            xyz, ring = xyz[keep], ring[keep]
            rng = np.linalg.norm(xyz, axis=1)
            body = encode(xyz, ring, intensity=np.minimum(rng * 10, 255), time=np.zeros(len(xyz)), layout=layout)
            sec = int(stamp)
            msg = PointCloud2(
                header=Header(stamp=Time(sec=sec, nanosec=round((stamp - sec) * 1e9)), frame_id=frame_id),
                height=body["height"],
                width=body["width"],
                fields=[
                    PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in body["fields"]
                ],
                is_bigendian=body["is_bigendian"],
                point_step=body["point_step"],
                row_step=body["row_step"],
                data=body["data"],
                is_dense=body["is_dense"],
            )
            writer.write(connection, round(stamp * 1e9), store.serialize_cdr(msg, POINTCLOUD2))
    return path
