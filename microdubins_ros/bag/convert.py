"""``bag convert IN OUT``: any bag this package reads (rosbag2 sqlite3 ``.db3`` or MCAP) written
as a new MCAP bag folder, payloads byte for byte.

Each topic keeps its name, type, serialization format, offered QoS profiles and type hash; the
schema is the definition the source stores (a ``.db3`` of schema version 4, an MCAP schema),
else the installed one (rosbag2's rule, :mod:`microdubins_ros.bag.msgdefs`). Messages keep
their log time; a ``.db3`` has only that one time (the receive time), which becomes the publish
time too. ROS-free.
"""
from __future__ import annotations

from pathlib import Path

from microdubins_ros.bag.metadata import BagMetadata
from microdubins_ros.bag.msgdefs import MessageDefinition, message_definition
from microdubins_ros.bag.reader import BagReader
from microdubins_ros.bag.writer import BagWriter, check_new_bag_folder


def convert(source: str | Path, output: str | Path, compression: str = "none") -> BagMetadata:
    """Write ``source`` as the MCAP bag folder ``output`` (never an existing one); its metadata.
    BagError (one line) for an unreadable source or an unwritable output."""
    check_new_bag_folder(Path(output))
    with BagReader(source) as reader:
        stored = {t.type: MessageDefinition(t.type, t.schema_encoding, t.schema_text)
                  for t in reader.topics.values() if t.schema_text}

        def definition(type_name: str) -> MessageDefinition:
            return stored.get(type_name) or message_definition(type_name)

        custom = reader.metadata.custom_data if reader.metadata is not None else {}
        with BagWriter(output, compression=compression, custom_data=custom,
                       definition_source=definition) as writer:
            ids = {name: writer.add_topic(name, t.type, t.offered_qos_profiles, t.type_hash,
                                          t.serialization_format)
                   for name, t in reader.topics.items()}
            for m in reader.messages():
                writer.write(ids[m.topic], m.data, m.log_time_ns, m.publish_time_ns)
        return writer.metadata
