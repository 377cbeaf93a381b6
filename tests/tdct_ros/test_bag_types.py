"""Type hashes in the bags come from rosbags' Typestore and equal what rosidl generated.

rosbag2 Jazzy writes each topic's RIHS01 type hash in the channel metadata and in
metadata.yaml; ``ros2 bag play`` compares it with the publishers'. The truth here is the
type description rosidl generated at build time (``share/<pkg>/msg/<Type>.json``), for every
type the recorder records and every tdct_msgs message.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from tdct_ros.bag_io import msgtype_name, type_hash
from tdct_ros.recorder_node import DEFAULT_TOPICS

SHARE = Path(sys.prefix) / "share"
TYPES = sorted({msgtype_name(c) for c in DEFAULT_TOPICS.values()}
               | {f"tdct_msgs/msg/{f.stem}" for f in (SHARE / "tdct_msgs" / "msg").glob("*.msg")})


def _rosidl_hash(msgtype: str) -> str:
    pkg, _, name = msgtype.split("/")
    doc = json.loads((SHARE / pkg / "msg" / f"{name}.json").read_text())
    return next(h["hash_string"] for h in doc["type_hashes"] if h["type_name"] == msgtype)


@pytest.mark.parametrize("msgtype", TYPES)
def test_typestore_hash_equals_the_rosidl_generated_one(msgtype):
    assert type_hash(msgtype).startswith("RIHS01_")
    assert type_hash(msgtype) == _rosidl_hash(msgtype)


def test_unknown_type_has_no_hash():
    assert type_hash("no_pkg/msg/Nothing") == ""
