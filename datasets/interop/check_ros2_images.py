"""Decodes the camera images of a ROS 2 bag written by `pbvs run --sensor image --record FILE
--format ros2` with `mcap-ros2-support` and `rosbags`, from the schema text in the file: every
/camera/image/compressed message is a sensor_msgs/msg/CompressedImage whose format names PNG and
whose data is a PNG of the camera's size, the same bytes for both decoders.

Usage: python3 check_ros2_images.py BAG.mcap EXPECTED_IMAGES WIDTH HEIGHT
"""
import struct
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

bag, expected, width, height = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
store = get_typestore(Stores.EMPTY)
registered = set()
n = 0
with open(bag, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, channel, message, ours in reader.iter_decoded_messages(topics=["/camera/image/compressed"]):
        assert schema.name == "sensor_msgs/msg/CompressedImage" and schema.encoding == "ros2msg", schema.name
        if schema.name not in registered:
            store.register(get_types_from_msg(schema.data.decode(), schema.name))
            registered.add(schema.name)
        theirs = store.deserialize_cdr(message.data, schema.name)
        data = bytes(ours.data)
        assert data == bytes(theirs.data.tolist()), "the decoders disagree on the image bytes"
        assert ours.format == theirs.format == "mono8; png compressed", ours.format
        assert data[:8] == b"\x89PNG\r\n\x1a\n", data[:8]
        w, h = struct.unpack(">II", data[16:24])
        assert (w, h) == (width, height), (w, h)
        stamp = ours.header.stamp.sec * 1_000_000_000 + ours.header.stamp.nanosec
        assert stamp == message.log_time, (stamp, message.log_time)
        n += 1
assert n == expected, (n, expected)
print(f"{n} camera images of a pbvs ROS 2 bag decoded alike by mcap-ros2-support and rosbags: OK")
