"""MCAP bags in the rosbag2 layout, written and read without rclpy (the ``bag`` layer).

Modules (import them directly; nothing is re-exported here):

- :mod:`.contract`: the topic contract ``msg_configs/topics.yaml`` as data, the record names;
- :mod:`.format`: MCAP opcodes and record heads, rosbag2 constants, :class:`~.format.BagError`;
- :mod:`.schema`: ``ros2msg`` schema text with every dependency, from the installed ``.msg``;
- :mod:`.qos`: the ``offered_qos_profiles`` YAML (written and parsed), rosbag2's playback QoS
  rule, the YAML emitter of the bag;
- :mod:`.writer`: :class:`~.writer.BagWriter`, bags Foxglove and ``ros2 bag`` read;
- :mod:`.reader`: :func:`~.reader.open_bag`, :func:`~.reader.iter_messages`, a streaming reader
  that recovers a truncated file;
- :mod:`.cdr`: a CDR decoder for the four message types a walk is rebuilt from;
- :mod:`.walk`: :func:`~.walk.rebuild_walk`, the one reconstruction of a recorded walk, and the
  ``biped_walker/parameters`` record.
"""
