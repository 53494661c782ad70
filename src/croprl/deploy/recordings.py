"""Recorded scans: rosbag2 (.db3 and .mcap) PointCloud2 topics via `rosbags`, and .pcd files via `pypcd4`.

`read_scans(path)` yields `Scan`s in recording order from a rosbag2 directory, a single .db3 or
.mcap file, a .pcd file or a directory of .pcd files (in name order, 0.1 s apart unless named by
stamp). `write_bag` records scans as a rosbag2 in a Velodyne driver's layout: how simulator scans
become a recording that `croprl replay` and the ROS 2 node read like a real one.

A recording that does not add up is a `RecordingError` before a scan of it is used: an .mcap whose
CRCs (chunk, data section, summary) do not match, a .db3 SQLite reports damaged, a .pcd whose
POINTS, WIDTH x HEIGHT and data disagree. A message that deserializes but whose PointCloud2 header
disagrees with its data is the reader's `CloudError` (strict) or a `Scan` carrying the error
(`strict=False`, as `croprl replay` reads: the robot would have stopped for that scan and driven on).
"""

from __future__ import annotations

import sqlite3
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from croprl.deploy import mcap_crc
from croprl.deploy.pointcloud2 import CloudError, decode, encode

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"


class RecordingError(ValueError):
    """A recording that cannot be read: missing, truncated, corrupt, or without the topic asked for."""


@dataclass
class Scan:
    stamp: float  # s, the message header's stamp (pcd: from the file name or its order)
    cloud: np.ndarray | None  # structured points with the recording's own fields; None where `error` says why
    frame_id: str = ""
    error: str | None = None  # why the message's cloud did not decode (read with strict=False)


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


def verify_bag(path: Path) -> list[str]:
    """Check the bag's storage files before any message is read; what was checked, one line a file.

    .mcap: every CRC the file carries. .db3: SQLite's own structural check (SQLite keeps no
    checksums of its pages, so a flipped bit inside a stored message passes it; the readers' header
    checks and the follower's per-scan checks are what stands behind it)."""
    notes = []
    for mcap in sorted(path.glob("*.mcap")):
        try:
            checked = mcap_crc.verify(mcap)
        except (mcap_crc.McapError, OSError) as error:
            raise RecordingError(f"{mcap} is corrupt: {error}") from error
        if checked.anything:
            parts = [f"{checked.chunks} chunk CRCs"] if checked.chunks else []
            parts += ["the data section CRC"] * checked.data_section + ["the summary CRC"] * checked.summary
            notes.append(f"{mcap.name}: {', '.join(parts)} match")
        else:
            notes.append(f"{mcap.name}: carries no CRCs (its writer left them out): corruption cannot be detected")
    for db3 in sorted(path.glob("*.db3")):
        notes.append(_check_sqlite(db3))
    return notes


def _check_sqlite(db3: Path) -> str:
    try:
        connection = sqlite3.connect(f"{db3.resolve().as_uri()}?mode=ro", uri=True)
        try:
            problems = [row[0] for row in connection.execute("PRAGMA quick_check").fetchall()]
        finally:
            connection.close()
    except sqlite3.DatabaseError as error:
        raise RecordingError(f"{db3} is corrupt: SQLite says {error}") from error
    if problems != ["ok"]:
        raise RecordingError(f"{db3} is corrupt: SQLite's check says {problems[0]}")
    return f"{db3.name}: SQLite's structural check passes (SQLite keeps no checksums of the messages)"


def read_bag(
    path: str | Path, topic: str | None = None, strict: bool = True, notes: Callable[[str], None] | None = None
) -> Iterator[Scan]:
    from rosbags.highlevel import AnyReader

    path = _bag_paths(Path(path))
    for note in verify_bag(path) if path.is_dir() else []:
        if notes is not None:
            notes(note)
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
        index = 0
        try:
            for connection, _, raw in reader.messages(connections=chosen):
                msg = reader.deserialize(raw, connection.msgtype)
                stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
                try:
                    yield Scan(stamp=stamp, cloud=decode(msg), frame_id=msg.header.frame_id)
                except CloudError as error:
                    where = f"message {index} on {connection.topic} (stamp {stamp:.3f} s)"
                    if strict:
                        raise RecordingError(f"{path}: {where}: {error}") from error
                    yield Scan(stamp=stamp, cloud=None, frame_id=msg.header.frame_id, error=f"{where}: {error}")
                index += 1
        except RecordingError:
            raise
        except Exception as error:
            raise RecordingError(f"{path}: a message could not be read ({type(error).__name__}: {error})") from error
    finally:
        reader.close()


def read_pcd(path: str | Path, stamp: float = 0.0) -> Scan:
    import pypcd4

    try:
        pc = pypcd4.PointCloud.from_path(path)
        cloud = np.atleast_1d(pc.pc_data)
        meta = pc.metadata
    except Exception as error:
        raise RecordingError(f"{path} is not a readable .pcd ({type(error).__name__}: {error})") from error
    _check_pcd(Path(path), meta, len(cloud))
    fields = list(pc.fields)
    structured = np.zeros(len(cloud), dtype=[(name, pc.types[i]) for i, name in enumerate(fields)])
    columns = pc.numpy()
    for i, name in enumerate(fields):
        structured[name] = columns[:, i]
    return Scan(stamp=stamp, cloud=structured)


def _check_pcd(path: Path, meta, loaded: int) -> None:
    """POINTS, WIDTH x HEIGHT and the data must agree: pypcd4 reads what POINTS says and no more (a
    binary file claiming fewer points reads as a partial scan; one cut short, as shorter rows)."""
    if meta.points != meta.width * meta.height:
        raise RecordingError(
            f"{path}: POINTS {meta.points} but WIDTH {meta.width} x HEIGHT {meta.height} = "
            f"{meta.width * meta.height}: the header disagrees with itself"
        )
    itemsize = meta.build_dtype().itemsize
    start, size = _pcd_data_start(path), path.stat().st_size
    encoding = str(getattr(meta.data, "value", meta.data))
    if encoding == "binary":
        held, expected = size - start, meta.points * itemsize
        if held != expected:
            raise RecordingError(
                f"{path}: holds {held} bytes of data ({held / itemsize:g} points of {itemsize} bytes), its header "
                f"promises POINTS {meta.points} ({expected} bytes): "
                + ("truncated" if held < expected else "the header disagrees with the data")
            )
    elif encoding == "binary_compressed":
        with open(path, "rb") as handle:
            handle.seek(start)
            sizes = handle.read(8)
        compressed, uncompressed = np.frombuffer(sizes, "<u4") if len(sizes) == 8 else (-1, -1)
        if uncompressed != meta.points * itemsize or start + 8 + int(compressed) != size:
            raise RecordingError(
                f"{path}: its compressed data holds {uncompressed} bytes in {compressed} ({size - start - 8} in the "
                f"file), its header promises POINTS {meta.points} x {itemsize} bytes: truncated or mislabelled"
            )
    if loaded != meta.points:
        raise RecordingError(f"{path}: holds {loaded} points, its header promises POINTS {meta.points}")


def _pcd_data_start(path: Path) -> int:
    """Where the data starts: after the header's DATA line (as pypcd4 parses it)."""
    with open(path, "rb") as handle:
        for _ in range(64):
            line = handle.readline()
            if not line:
                break
            if line.strip().upper().startswith(b"DATA"):
                return handle.tell()
    raise RecordingError(f"{path}: no DATA line in its header")


def read_scans(
    path: str | Path,
    topic: str | None = None,
    period: float = 0.1,
    strict: bool = True,
    notes: Callable[[str], None] | None = None,
) -> Iterator[Scan]:
    """Every scan of a recording: rosbag2 directory or file, .pcd file, or directory of .pcd files.

    `strict`: a message whose cloud does not decode is a RecordingError (else a Scan with `error`);
    `notes` is told what integrity checks the recording passed."""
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
    yield from read_bag(path, topic, strict=strict, notes=notes)


def simulated_intensity(xyz: np.ndarray) -> np.ndarray:
    """An intensity for simulated returns (N, 3), which have none: 10 per metre of range, at most 255.
    Nothing reads it back (the row map is geometry only); drivers publish the field, so recordings do."""
    return np.minimum(np.linalg.norm(xyz, axis=1) * 10, 255)


def write_bag(
    path: str | Path,
    scans: list[tuple[float, np.ndarray, np.ndarray]],
    topic: str = "/velodyne_points",
    frame_id: str = "velodyne",
    layout: str = "velodyne",
    storage: str = "mcap",
) -> Path:
    """Record (stamp s, xyz (N, 3), ring (N,)) scans as a rosbag2 (storage "mcap" or "sqlite3").

    An .mcap gets its CRCs (chunks, data section, summary), which the rosbags writer leaves at zero."""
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
            body = encode(xyz, ring, intensity=simulated_intensity(xyz), time=np.zeros(len(xyz)), layout=layout)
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
    for mcap in path.glob("*.mcap"):
        mcap_crc.seal(mcap)
    return path
