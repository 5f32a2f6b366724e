"""Small real ROS bags for the tests, written with rosbags' own writers (no hand-made binary)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def image_message(typestore, frame: np.ndarray, stamp_ns: int, encoding: str = "mono8"):
    """A sensor_msgs/Image (mono8, rgb8, bgr8) or, for encoding "jpeg"/"png", a CompressedImage."""
    types = typestore.types
    header_type = types["std_msgs/msg/Header"]
    seq = {"seq": 0} if "seq" in header_type.__dataclass_fields__ else {}  # ROS 1 headers have one
    stamp = types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    header = header_type(**seq, stamp=stamp, frame_id="camera")
    if encoding in ("jpeg", "png"):
        ok, data = cv2.imencode(f".{encoding}", frame)
        assert ok
        return types["sensor_msgs/msg/CompressedImage"](header=header, format=encoding, data=data.ravel())
    image = frame if encoding == "mono8" else cv2.cvtColor(frame, cv2.COLOR_GRAY2RGB)
    if encoding == "bgr8":
        image = image[:, :, ::-1]
    image = np.ascontiguousarray(image)
    return types["sensor_msgs/msg/Image"](
        header=header,
        height=image.shape[0],
        width=image.shape[1],
        encoding=encoding,
        is_bigendian=0,
        step=image.shape[1] * (1 if image.ndim == 2 else 3),
        data=image.ravel(),
    )


def write_bag(
    path: Path,
    topics: dict[str, tuple[list[np.ndarray], list[int]]],
    ros: int = 1,
    storage: str = "sqlite3",
    encoding: str = "mono8",
    other_topics: tuple[str, ...] = (),
    received: list[int] | None = None,
) -> Path:
    """Write ``topics`` (name: (frames, stamps in ns)) as a ROS 1 bag or a ROS 2 bag
    (storage "sqlite3" or "mcap"); ``other_topics`` get one std_msgs/String each.
    ``received``: the bag's receive times (ns) of each topic's messages, in order (default
    their stamps)."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    serialize = typestore.serialize_ros1 if ros == 1 else typestore.serialize_cdr
    if ros == 1:
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    msgtype = "sensor_msgs/msg/CompressedImage" if encoding in ("jpeg", "png") else "sensor_msgs/msg/Image"
    with writer:
        for name in other_topics:
            connection = writer.add_connection(name, "std_msgs/msg/String", typestore=typestore)
            message = typestore.types["std_msgs/msg/String"](data="hello")
            writer.write(connection, 1, serialize(message, "std_msgs/msg/String"))
        for name, (frames, stamps) in topics.items():
            connection = writer.add_connection(name, msgtype, typestore=typestore)
            for frame, stamp, at in zip(frames, stamps, received or stamps, strict=True):
                message = image_message(typestore, frame, int(stamp), encoding)
                writer.write(connection, int(at), serialize(message, msgtype))
    return path
