"""biped_sim.bag: MCAP in the rosbag2 layout, read back by us and by Foxglove's decoder.

Real CDR bytes come from rclpy's serializer; Foxglove's ``mcap_ros2`` decoder gets nothing but the
schema text stored in the file, so decoding every message proves the definitions are complete.
"""
from __future__ import annotations

import array
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time

import pytest
import yaml

from biped_sim.bag.format import BagError
from biped_sim.bag.writer import BagWriter, check_bag_path
from biped_sim.bag.schema import _PRIMITIVES, find_msg_file, schema_text
from biped_sim.bag.reader import iter_messages, open_bag
from biped_sim.bag.format import RMW_DURATION_INFINITE
from biped_sim.bag.qos import qos_profiles_yaml, rosbag2_yaml

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
QOS_RELIABLE = dict(history="keep_last", depth=1000, reliability="reliable",
                    durability="volatile", deadline_ns=None, lifespan_ns=None,
                    liveliness="automatic", liveliness_lease_duration_ns=None,
                    avoid_ros_namespace_conventions=False)
QOS_CLOCK = dict(QOS_RELIABLE, depth=1, reliability="best_effort")
QOS_DIAG = dict(QOS_RELIABLE, depth=10, durability="transient_local")


def _messages():
    """(topic, type, qos, rclpy message) samples of every type in msg_configs/topics.yaml."""
    from builtin_interfaces.msg import Duration, Time
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import Point, Pose, Quaternion, Vector3, Vector3Stamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import ColorRGBA, Float64MultiArray, Header, MultiArrayDimension
    from std_msgs.msg import MultiArrayLayout
    from visualization_msgs.msg import Marker, MarkerArray

    out = []
    for k in range(5):
        stamp = Time(sec=100 + k, nanosec=250_000_000 * (k % 4))
        js = JointState(header=Header(stamp=stamp, frame_id="world"),
                        name=["stance_leg", "swing_leg"], position=[0.2 + k, -0.2 - k],
                        velocity=[-1.5 * k, 0.25], effort=[0.0, 0.125 * k])
        out.append(("joint_states", "sensor_msgs/msg/JointState", QOS_RELIABLE, js))
        out.append(("/clock", "rosgraph_msgs/msg/Clock", QOS_CLOCK, Clock(clock=stamp)))
        out.append(("heel_impulse_cmd", "geometry_msgs/msg/Vector3Stamped", QOS_RELIABLE,
                    Vector3Stamped(header=Header(stamp=stamp, frame_id="trailing_leg"),
                                   vector=Vector3(x=0.5 * k - 4.0, y=0.0, z=0.0))))
        out.append(("step_summary", "std_msgs/msg/Float64MultiArray", QOS_RELIABLE,
                    Float64MultiArray(layout=MultiArrayLayout(
                        dim=[MultiArrayDimension(label="k,t_start,x_k", size=3, stride=3)],
                        data_offset=0), data=[float(k), 1.5 * k, -0.2083])))
        markers = [Marker(header=Header(stamp=stamp, frame_id="world"), ns="legs", id=i,
                          type=Marker.LINE_STRIP, action=Marker.ADD,
                          pose=Pose(position=Point(x=0.5 * k, y=0.0, z=1.0),
                                    orientation=Quaternion(w=1.0)),
                          scale=Vector3(x=0.05, y=0.0, z=0.0),
                          color=ColorRGBA(r=1.0, g=0.5, b=0.25, a=1.0),
                          lifetime=Duration(sec=0, nanosec=500_000_000),
                          points=[Point(x=0.0, y=0.0, z=0.0), Point(x=0.25 * i, y=0.0, z=1.0)],
                          text=f"leg {i}")
                   for i in range(2)]
        out.append(("walker_markers", "visualization_msgs/msg/MarkerArray", QOS_RELIABLE,
                    MarkerArray(markers=markers)))
        if k in (0, 4):
            out.append(("diagnostics", "diagnostic_msgs/msg/DiagnosticArray", QOS_DIAG,
                        DiagnosticArray(header=Header(stamp=stamp), status=[DiagnosticStatus(
                            level=DiagnosticStatus.OK if k == 0 else DiagnosticStatus.WARN,
                            name="biped_simulator", message="walking" if k == 0 else "done",
                            hardware_id="sim",
                            values=[KeyValue(key="step", value=str(k))])])))
    return out


def _write_sample(path, compression="zstd", chunk_size=1 << 20):
    """Write the samples; returns (written rows, rclpy messages), rows as iter_messages gives."""
    from rclpy.serialization import serialize_message
    rows, msgs = [], []
    with BagWriter(path, compression=compression, chunk_size=chunk_size,
                     custom_data={"scenario": "period1"}) as w:
        ids = {}
        for i, (topic, type_name, qos, msg) in enumerate(_messages()):
            if topic not in ids:
                ids[topic] = w.add_topic(topic, type_name,
                                         offered_qos_profiles=qos_profiles_yaml([qos]),
                                         type_hash=f"RIHS01_{'0' * 63}{len(ids)}")
            data = serialize_message(msg)
            log, pub = 1_700_000_000_000_000_000 + 1000 * i, 1_700_000_000_000_000_000 + 999 * i
            w.write(ids[topic], data, log, pub)
            rows.append((topic, type_name, log, pub, data))
            msgs.append(msg)
        w.add_metadata("biped_walker/parameters", {"strike_angle": "0.4", "a": "119.7"})
    return rows, msgs


@pytest.fixture
def sample(tmp_path):
    path = str(tmp_path / "run.mcap")
    rows, msgs = _write_sample(path)
    return path, rows, msgs


# -- writing and reading back ----------------------------------------------------------------

def test_round_trip_counts_times_bytes_metadata(sample):
    path, rows, _ = sample
    bag = open_bag(path)
    assert not bag.recovered and bag.recovery_note is None, "a closed bag reads from its summary"
    assert bag.profile == "ros2", f"profile {bag.profile!r}"
    assert bag.library.startswith("biped_walker bag.py / mcap "), bag.library
    assert bag.compression == {"zstd"}, bag.compression
    assert bag.message_count == len(rows), f"{bag.message_count} != {len(rows)}"
    assert bag.start_ns == rows[0][2] and bag.end_ns == rows[-1][2], (bag.start_ns, bag.end_ns)
    assert bag.duration_ns == rows[-1][2] - rows[0][2], bag.duration_ns
    assert bag.size_bytes == os.path.getsize(path), "size_bytes is the file size"
    expected = {}
    for topic, type_name, *_ in rows:
        expected.setdefault(topic, [type_name, 0])[1] += 1
    got = {t: [i.type, i.count] for t, i in bag.topics.items()}
    assert got == expected, f"topics {got} != {expected}"
    for info in bag.topics.values():
        assert info.message_encoding == "cdr", info
        assert info.type_hash.startswith("RIHS01_"), info
        assert yaml.safe_load(info.qos)[0]["history"] == "keep_last", info.qos
    assert bag.metadata["biped_walker/parameters"] == {"strike_angle": "0.4", "a": "119.7"}, \
        bag.metadata
    read = list(iter_messages(bag))
    assert read == rows, "iter_messages gives back every row (topic, type, times, bytes) in order"
    assert list(iter_messages(path)) == rows, "iter_messages accepts a path too"


def test_topic_filter(sample):
    path, rows, _ = sample
    want = {"/clock", "diagnostics"}
    got = list(iter_messages(path, topics=want))
    assert got == [r for r in rows if r[0] in want], "the filter keeps file order of those topics"
    assert list(iter_messages(path, topics=["nope"])) == [], "an absent topic gives nothing"


@pytest.mark.parametrize("compression", ["lz4", "none"])
def test_other_compressions(tmp_path, compression):
    path = str(tmp_path / f"{compression}.mcap")
    rows, _ = _write_sample(path, compression=compression, chunk_size=512)
    bag = open_bag(path)
    assert bag.compression == {compression}, bag.compression
    assert list(iter_messages(bag)) == rows, f"{compression} round trip"


def _same(a, b, where="msg"):
    """Compare an rclpy message with Foxglove's decoded object, field by field."""
    if hasattr(a, "get_fields_and_field_types"):
        for name in a.get_fields_and_field_types():
            _same(getattr(a, name), getattr(b, name), f"{where}.{name}")
        return
    if isinstance(a, bytes) and len(a) == 1 and isinstance(b, int):   # the `byte` type
        assert a[0] == b, f"{where}: {a!r} != {b!r}"
        return
    if isinstance(a, (list, tuple, array.array, bytes)) or type(a).__name__ == "ndarray":
        a, b = list(a), list(b)
        assert len(a) == len(b), f"{where}: length {len(a)} != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{i}]")
        return
    assert a == b, f"{where}: {a!r} != {b!r}"


def test_foxglove_decodes_every_message_from_the_schema_text_alone(sample):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    path, rows, msgs = sample
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = list(reader.iter_decoded_messages(log_time_order=False))
    assert len(decoded) == len(msgs), f"{len(decoded)} decoded of {len(msgs)}"
    for (schema, channel, message, value), original, row in zip(decoded, msgs, rows):
        assert channel.topic == row[0] and schema.name == row[1], (channel.topic, schema.name)
        assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr", schema
        assert message.sequence >= 1, "sequence numbers count per channel from 1"
        _same(original, value, f"{row[0]}")


def test_sequence_numbers_count_per_channel(sample):
    from mcap.reader import make_reader
    path, rows, _ = sample
    with open(path, "rb") as f:
        seqs = {}
        for _s, channel, message in make_reader(f).iter_messages(log_time_order=False):
            seqs.setdefault(channel.topic, []).append(message.sequence)
    for topic, s in seqs.items():
        assert s == list(range(1, len(s) + 1)), f"{topic}: sequences {s}"


# -- schema text -----------------------------------------------------------------------------

def _msg(pkg, name):
    return open(find_msg_file(f"{pkg}/msg/{name}"), encoding="utf-8").read()


def test_schema_text_literal_for_a_simple_type():
    want = (_msg("std_msgs", "Header") + "\n" + "=" * 80 + "\nMSG: builtin_interfaces/Time\n"
            + _msg("builtin_interfaces", "Time"))
    assert schema_text("std_msgs/msg/Header") == want, "root text, delimiter, MSG: pkg/Type"
    assert schema_text("std_msgs/Header") == want, "pkg/Type spelling accepted"
    assert schema_text("builtin_interfaces/msg/Time") == _msg("builtin_interfaces", "Time"), \
        "a type without dependencies is its .msg text"


@pytest.mark.parametrize("type_name", ["visualization_msgs/msg/MarkerArray",
                                       "diagnostic_msgs/msg/DiagnosticArray",
                                       "sensor_msgs/msg/JointState",
                                       "std_msgs/msg/Float64MultiArray"])
def test_schema_text_lists_every_dependency_once(type_name):
    import re
    text = schema_text(type_name)
    sections = text.split("\n" + "=" * 80 + "\n")
    names = [s.split("\n", 1)[0] for s in sections[1:]]
    assert all(n.startswith("MSG: ") for n in names), names
    names = [n[5:] for n in names]
    assert len(names) == len(set(names)), f"a dependency repeated: {names}"
    known = {type_name.replace("/msg/", "/")} | set(names)
    for sec in sections:
        pkg = (sec[5:].split("/")[0] if sec.startswith("MSG: ") else type_name.split("/")[0])
        body = sec.split("\n", 1)[1] if sec.startswith("MSG: ") else sec
        for line in body.splitlines():
            line = line.split("#", 1)[0].strip()
            if not line or "=" in line.split()[-1] or len(line.split()) < 2:
                continue
            t = re.sub(r"\[.*\]$", "", line.split()[0])
            if t.split("<")[0] in _PRIMITIVES:
                continue
            full = t if "/" in t else f"{pkg}/{t}"
            assert full in known, f"{type_name}: {full} is used but has no MSG: section"
    if type_name.endswith("MarkerArray"):
        for dep in ("visualization_msgs/Marker", "visualization_msgs/UVCoordinate",
                    "visualization_msgs/MeshFile", "sensor_msgs/CompressedImage",
                    "builtin_interfaces/Duration", "builtin_interfaces/Time", "std_msgs/Header",
                    "geometry_msgs/Pose", "std_msgs/ColorRGBA"):
            assert dep in names, f"MarkerArray needs {dep}; has {names}"


def test_schema_text_unknown_type_names_it():
    with pytest.raises(BagError, match="foo_msgs/msg/Bar"):
        schema_text("foo_msgs/msg/Bar")
    with pytest.raises(BagError, match="not understood"):
        schema_text("JointState")


# -- rosbag2 metadata and QoS ----------------------------------------------------------------

def test_offered_qos_profiles_format():
    text = qos_profiles_yaml([QOS_DIAG, dict(QOS_CLOCK, deadline_ns=1_500_000_000)])
    assert text.startswith("- history: keep_last\n  depth: 10\n  reliability: reliable\n"
                           "  durability: transient_local\n  deadline:\n    sec: 9223372036\n"
                           "    nsec: 854775807\n"), text
    assert not text.endswith("\n"), "YAML::Dump adds no final newline"
    p = yaml.safe_load(text)
    assert [q["reliability"] for q in p] == ["reliable", "best_effort"], p
    assert p[1]["deadline"] == {"sec": 1, "nsec": 500_000_000}, p[1]
    assert p[0]["liveliness"] == "automatic" and p[0]["avoid_ros_namespace_conventions"] is False
    assert list(p[0]) == ["history", "depth", "reliability", "durability", "deadline",
                          "lifespan", "liveliness", "liveliness_lease_duration",
                          "avoid_ros_namespace_conventions"], "rosbag2's key order"
    with pytest.raises(BagError, match="reliability"):
        qos_profiles_yaml([dict(reliability="sometimes")])


def test_parse_offered_qos_reads_the_text_and_the_sequence_of_every_version(sample):
    """Old bags hold the version-8 text in serialized_metadata, new ones the version-9 sequence;
    channel metadata is text in both. Each form gives the same policies."""
    from biped_sim.bag.qos import offered_qos_maps, parse_offered_qos
    path, _rows, _ = sample
    bag = open_bag(path)
    doc = yaml.safe_load(bag.metadata["rosbag2"]["serialized_metadata"])
    seen = 0
    for entry in doc["topics_with_message_count"]:
        tm = entry["topic_metadata"]
        text = bag.topics[tm["name"]].qos
        assert isinstance(tm["offered_qos_profiles"], list) and isinstance(text, str), tm
        assert parse_offered_qos(tm["offered_qos_profiles"], tm["name"]) == \
            parse_offered_qos(text, tm["name"]) != [], tm["name"]
        assert offered_qos_maps(text, tm["name"]) == tm["offered_qos_profiles"], tm["name"]
        seen += 1
    assert seen == 6, seen
    v8 = ("- history: 2\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n"
          "    sec: 2147483647\n    nsec: 2147483647\n  liveliness: 1")
    v9 = offered_qos_maps(v8, "/x")
    assert (v9[0]["history"], v9[0]["reliability"], v9[0]["durability"]) == (
        "keep_all", "reliable", "volatile"), v9
    assert v9[0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}, "Connext's Foxy infinity"
    assert parse_offered_qos(v8, "/x") == parse_offered_qos(v9, "/x"), "v8 text = v9 sequence"
    assert parse_offered_qos(v8, "/x")[0]["deadline_ns"] is None, "infinite"
    assert parse_offered_qos("", "/x") == parse_offered_qos([], "/x") == [], "no profile"
    with pytest.raises(BagError, match="not a list"):
        parse_offered_qos({"history": "keep_last"}, "/x")
    with pytest.raises(BagError, match="whole number"):
        offered_qos_maps([{"depth": "ten"}], "/x")


# -- YAML by PyYAML: byte for byte what the hand-written emitter (before PyYAML) wrote ---------
# The inputs are the shapes the writer emits (dicts, lists, str, int, bool, None; dicts of
# scalars, lists and dicts at any depth). Outside them the old emitter wrote YAML that does not
# decode to its input, which PyYAML does not reproduce: a plain-looking string that ends in a
# newline ("x\n" was written plain, read back as "x"), an empty list as a sequence item (written
# as the string "[]"), keys that YAML must quote (written raw). None of those can reach a bag:
# topic names, types, type hashes, QoS text, a ``.mcap`` file name and the recorder's
# custom_data.

# (tree, what the hand-written YAML emitter before PyYAML wrote for it), frozen
FROZEN_TREES = [
    ({'a': 1},
     'a: 1'),
    ({'a': None,
      'b': True,
      'c': False,
      'd': 0,
      'e': -5,
      'f': 9223372036,
      'g': 1180591620717411303424},
     'a: ~\n'
     'b: true\n'
     'c: false\n'
     'd: 0\n'
     'e: -5\n'
     'f: 9223372036\n'
     'g: 1180591620717411303424'),
    ({'empty_map': {}, 'empty_list': [], 'nested': {'empty_list': [], 'x': {}}},
     'empty_map: ~\n'
     'empty_list:\n'
     '  []\n'
     'nested:\n'
     '  empty_list:\n'
     '    []\n'
     '  x: ~'),
    ([1, 'two', None, True],
     '- 1\n'
     '- two\n'
     '- ~\n'
     '- true'),
    ([{'a': 1, 'b': {'c': [1, 2]}}, {'d': []}],
     '- a: 1\n'
     '  b:\n'
     '    c:\n'
     '      - 1\n'
     '      - 2\n'
     '- d:\n'
     '    []'),
    ([[1, 2], [[3], {'k': 'v'}]],
     '- - 1\n'
     '  - 2\n'
     '- - - 3\n'
     '  - k: v'),
    ({'list': [{'x': [{'y': {'z': [None]}}]}]},
     'list:\n'
     '  - x:\n'
     '      - y:\n'
     '          z:\n'
     '            - ~'),
    ({'plain': ['keep_last', '/clock', 'sensor_msgs/msg/JointState', '_x', 'a.b-c/d', 'Key-2',
                'RIHS01_0123456789abcdef0123456789abcdef0123456789abcdef0123456789abcdef',
                'walk.mcap', 'tRue', 'Nulls', 'yess']},
     'plain:\n'
     '  - keep_last\n'
     '  - /clock\n'
     '  - sensor_msgs/msg/JointState\n'
     '  - _x\n'
     '  - a.b-c/d\n'
     '  - Key-2\n'
     '  - RIHS01_0123456789abcdef0123456789abcdef0123456789abcdef0123456789a'
     'bcdef\n'
     '  - walk.mcap\n'
     '  - "tRue"\n'
     '  - Nulls\n'
     '  - yess'),
    ({'keywords': ['true', 'False', 'YES', 'no', 'On', 'OFF', 'null', 'NULL', 'Null', 'y', 'Y',
                   'n', 'N', '~']},
     'keywords:\n'
     '  - "true"\n'
     '  - "False"\n'
     '  - "YES"\n'
     '  - "no"\n'
     '  - "On"\n'
     '  - "OFF"\n'
     '  - "null"\n'
     '  - "NULL"\n'
     '  - "Null"\n'
     '  - "y"\n'
     '  - "Y"\n'
     '  - "n"\n'
     '  - "N"\n'
     '  - "~"'),
    ({'numbers_as_text': ['123', '-3', '1.5', '.inf', '.nan', '0x1F', '1_000', '2020-01-01',
                          '12:30', '+1', '0o7']},
     'numbers_as_text:\n'
     '  - "123"\n'
     '  - "-3"\n'
     '  - "1.5"\n'
     '  - ".inf"\n'
     '  - ".nan"\n'
     '  - "0x1F"\n'
     '  - "1_000"\n'
     '  - "2020-01-01"\n'
     '  - "12:30"\n'
     '  - "+1"\n'
     '  - "0o7"'),
    ({'quoted': ['', ' ', 'a b', 'a: b', 'a:b', '#c', '- x', '[x]', '{x}', '&a', '*a', '!t', '|',
                 '>', '%', '@', '`', '?', '=', '<<', 'x,y', 'x#y', 'tail ', ' lead']},
     'quoted:\n'
     '  - ""\n'
     '  - " "\n'
     '  - "a b"\n'
     '  - "a: b"\n'
     '  - "a:b"\n'
     '  - "#c"\n'
     '  - "- x"\n'
     '  - "[x]"\n'
     '  - "{x}"\n'
     '  - "&a"\n'
     '  - "*a"\n'
     '  - "!t"\n'
     '  - "|"\n'
     '  - ">"\n'
     '  - "%"\n'
     '  - "@"\n'
     '  - "`"\n'
     '  - "?"\n'
     '  - "="\n'
     '  - "<<"\n'
     '  - "x,y"\n'
     '  - "x#y"\n'
     '  - "tail "\n'
     '  - " lead"'),
    ({'escapes': ['say "hi"', 'back\\slash', 'tab\there', 'line\nbreak', 'cr\rx', 'bell\x08x',
                  'ff\x0cx', "it's", 'a\n\nb']},
     'escapes:\n'
     '  - "say \\"hi\\""\n'
     '  - "back\\\\slash"\n'
     '  - "tab\\there"\n'
     '  - "line\\nbreak"\n'
     '  - "cr\\rx"\n'
     '  - "bell\\bx"\n'
     '  - "ff\\fx"\n'
     '  - "it\'s"\n'
     '  - "a\\n\\nb"'),
    ({'unicode': ['é', 'wälk.mcap', '中文', '😀.mcap', 'ünï cödé', '\xa0nbsp']},
     'unicode:\n'
     '  - "é"\n'
     '  - "wälk.mcap"\n'
     '  - "中文"\n'
     '  - "😀.mcap"\n'
     '  - "ünï cödé"\n'
     '  - "\xa0nbsp"'),
    ({'control': ['\x00', '\x01x', '\x07', '\x0b', '\x1b[0m', '\x7f', '\x85', '\u2028',
                  '\ufeff']},
     'control:\n'
     '  - "\\u0000"\n'
     '  - "\\u0001x"\n'
     '  - "\\u0007"\n'
     '  - "\\u000b"\n'
     '  - "\\u001b[0m"\n'
     '  - "\x7f"\n'
     '  - "\x85"\n'
     '  - "\u2028"\n'
     '  - "\ufeff"'),
    ({'offered_qos_profiles': '- history: keep_last\n  depth: 10\n  reliability: reliable',
      'multi': 'a\nb\nc',
      'trailing': '- x\n'},
     'offered_qos_profiles: "- history: keep_last\\n  depth: 10\\n  reliabilit'
     'y: reliable"\n'
     'multi: "a\\nb\\nc"\n'
     'trailing: "- x\\n"'),
    ({'keys with space': 1, 'a:b': 2, 'é': 3, 'Key-2': 4, 'x/y': 5, '_k': 6},
     'keys with space: 1\n'
     'a:b: 2\n'
     'é: 3\n'
     'Key-2: 4\n'
     'x/y: 5\n'
     '_k: 6'),
    ({'deep': {'er': {'and': {'deeper': {'still': [{'x': 1, 'y': [2, {'z': {}}]}]}}}}},
     'deep:\n'
     '  er:\n'
     '    and:\n'
     '      deeper:\n'
     '        still:\n'
     '          - x: 1\n'
     '            y:\n'
     '              - 2\n'
     '              - z: ~'),
    ([{'history': 'keep_last',
       'depth': 10,
       'deadline': {'sec': 9223372036, 'nsec': 854775807},
       'avoid_ros_namespace_conventions': False}],
     '- history: keep_last\n'
     '  depth: 10\n'
     '  deadline:\n'
     '    sec: 9223372036\n'
     '    nsec: 854775807\n'
     '  avoid_ros_namespace_conventions: false'),
    ({'custom_data': None,
      'ros_distro': 'jazzy',
      'compression_format': '',
      'relative_file_paths': ['run.mcap'],
      'files': [{'path': 'run.mcap', 'message_count': 3}]},
     'custom_data: ~\n'
     'ros_distro: jazzy\n'
     'compression_format: ""\n'
     'relative_file_paths:\n'
     '  - run.mcap\n'
     'files:\n'
     '  - path: run.mcap\n'
     '    message_count: 3'),
    ({'custom_data': {'recorded_by': 'biped_walker recorder_node',
                      'scenario': 'period1',
                      'odd': 'x: y # z',
                      'empty': ''}},
     'custom_data:\n'
     '  recorded_by: "biped_walker recorder_node"\n'
     '  scenario: period1\n'
     '  odd: "x: y # z"\n'
     '  empty: ""'),
    ([['a']],
     '- - a'),
]

# (profiles, qos_profiles_yaml(profiles) as the hand-written emitter wrote it), frozen
FROZEN_QOS = [
    ([],
     '[]'),
    ([{}],
     '- history: system_default\n'
     '  depth: 0\n'
     '  reliability: system_default\n'
     '  durability: system_default\n'
     '  deadline:\n'
     '    sec: 0\n'
     '    nsec: 0\n'
     '  lifespan:\n'
     '    sec: 0\n'
     '    nsec: 0\n'
     '  liveliness: system_default\n'
     '  liveliness_lease_duration:\n'
     '    sec: 0\n'
     '    nsec: 0\n'
     '  avoid_ros_namespace_conventions: false'),
    ([{'history': 'keep_last',
       'depth': 1000,
       'reliability': 'reliable',
       'durability': 'volatile',
       'deadline_ns': None,
       'lifespan_ns': None,
       'liveliness': 'automatic',
       'liveliness_lease_duration_ns': None,
       'avoid_ros_namespace_conventions': False}],
     '- history: keep_last\n'
     '  depth: 1000\n'
     '  reliability: reliable\n'
     '  durability: volatile\n'
     '  deadline:\n'
     '    sec: 9223372036\n'
     '    nsec: 854775807\n'
     '  lifespan:\n'
     '    sec: 9223372036\n'
     '    nsec: 854775807\n'
     '  liveliness: automatic\n'
     '  liveliness_lease_duration:\n'
     '    sec: 9223372036\n'
     '    nsec: 854775807\n'
     '  avoid_ros_namespace_conventions: false'),
    ([{'history': 'keep_last',
       'depth': 10,
       'reliability': 'reliable',
       'durability': 'transient_local',
       'deadline_ns': None,
       'lifespan_ns': None,
       'liveliness': 'automatic',
       'liveliness_lease_duration_ns': None,
       'avoid_ros_namespace_conventions': False},
      {'history': 'keep_last',
       'depth': 1,
       'reliability': 'best_effort',
       'durability': 'volatile',
       'deadline_ns': 1500000000,
       'lifespan_ns': None,
       'liveliness': 'automatic',
       'liveliness_lease_duration_ns': None,
       'avoid_ros_namespace_conventions': False}],
     '- history: keep_last\n'
     '  depth: 10\n'
     '  reliability: reliable\n'
     '  durability: transient_local\n'
     '  deadline:\n'
     '    sec: 9223372036\n'
     '    nsec: 854775807\n'
     '  lifespan:\n'
     '    sec: 9223372036\n'
     '    nsec: 854775807\n'
     '  liveliness: automatic\n'
     '  liveliness_lease_duration:\n'
     '    sec: 9223372036\n'
     '    nsec: 854775807\n'
     '  avoid_ros_namespace_conventions: false\n'
     '- history: keep_last\n'
     '  depth: 1\n'
     '  reliability: best_effort\n'
     '  durability: volatile\n'
     '  deadline:\n'
     '    sec: 1\n'
     '    nsec: 500000000\n'
     '  lifespan:\n'
     '    sec: 9223372036\n'
     '    nsec: 854775807\n'
     '  liveliness: automatic\n'
     '  liveliness_lease_duration:\n'
     '    sec: 9223372036\n'
     '    nsec: 854775807\n'
     '  avoid_ros_namespace_conventions: false'),
    ([{'history': 'KEEP_ALL',
       'reliability': 'Best_Available',
       'durability': 'best_available',
       'liveliness': 'manual_by_topic',
       'lifespan_ns': 0,
       'deadline_ns': 1,
       'liveliness_lease_duration_ns': 999999999999,
       'avoid_ros_namespace_conventions': True}],
     '- history: keep_all\n'
     '  depth: 0\n'
     '  reliability: best_available\n'
     '  durability: best_available\n'
     '  deadline:\n'
     '    sec: 0\n'
     '    nsec: 1\n'
     '  lifespan:\n'
     '    sec: 0\n'
     '    nsec: 0\n'
     '  liveliness: manual_by_topic\n'
     '  liveliness_lease_duration:\n'
     '    sec: 999\n'
     '    nsec: 999999999\n'
     '  avoid_ros_namespace_conventions: true'),
    ([{'history': 'system_default', 'depth': 0},
      {'history': 'unknown',
       'depth': 7,
       'reliability': 'unknown',
       'durability': 'unknown',
       'liveliness': 'unknown'}],
     '- history: system_default\n'
     '  depth: 0\n'
     '  reliability: system_default\n'
     '  durability: system_default\n'
     '  deadline:\n'
     '    sec: 0\n'
     '    nsec: 0\n'
     '  lifespan:\n'
     '    sec: 0\n'
     '    nsec: 0\n'
     '  liveliness: system_default\n'
     '  liveliness_lease_duration:\n'
     '    sec: 0\n'
     '    nsec: 0\n'
     '  avoid_ros_namespace_conventions: false\n'
     '- history: unknown\n'
     '  depth: 7\n'
     '  reliability: unknown\n'
     '  durability: unknown\n'
     '  deadline:\n'
     '    sec: 0\n'
     '    nsec: 0\n'
     '  lifespan:\n'
     '    sec: 0\n'
     '    nsec: 0\n'
     '  liveliness: unknown\n'
     '  liveliness_lease_duration:\n'
     '    sec: 0\n'
     '    nsec: 0\n'
     '  avoid_ros_namespace_conventions: false'),
]

# (bag written, BagWriter.serialized_metadata()), frozen. Version 9 as rosbag2 0.26 writes it:
# offered_qos_profiles a sequence of QoS maps (the hand-written emitter wrote the version-8
# string here), starting_time nanoseconds::max() with no message. Checked once against yaml-cpp
# 0.8.0 (Jazzy's) with a C++ port of rosbag2 0.26.5's convert<BagMetadata> decode and encode:
# decode accepts each, and encode + YAML::Dump gives the same text, but for the order of
# custom_data (an unordered_map there) and yaml-cpp writing "biped_walker recorder_node" plain.
FROZEN_METADATA = [
    ({'file': 'y.mcap', 'custom_data': None, 'topics': [], 'messages': []},
     'version: 9\n'
     'storage_identifier: mcap\n'
     'duration:\n'
     '  nanoseconds: 0\n'
     'starting_time:\n'
     '  nanoseconds_since_epoch: 9223372036854775807\n'
     'message_count: 0\n'
     'topics_with_message_count:\n'
     '  []\n'
     'compression_format: ""\n'
     'compression_mode: ""\n'
     'relative_file_paths:\n'
     '  - y.mcap\n'
     'files:\n'
     '  - path: y.mcap\n'
     '    starting_time:\n'
     '      nanoseconds_since_epoch: 9223372036854775807\n'
     '    duration:\n'
     '      nanoseconds: 0\n'
     '    message_count: 0\n'
     'custom_data: ~\n'
     'ros_distro: jazzy'),
    ({'file': 'run.mcap', 'custom_data': {'scenario': 'period1'}, 'topics': [0, 1, 2], 'messages': [(0, 1700000000000000000), (1, 1700000000000001000), (0, 1700000000000000500), (2, 1700000000000009999)]},
     'version: 9\n'
     'storage_identifier: mcap\n'
     'duration:\n'
     '  nanoseconds: 9999\n'
     'starting_time:\n'
     '  nanoseconds_since_epoch: 1700000000000000000\n'
     'message_count: 4\n'
     'topics_with_message_count:\n'
     '  - topic_metadata:\n'
     '      name: joint_states\n'
     '      type: sensor_msgs/msg/JointState\n'
     '      serialization_format: cdr\n'
     '      offered_qos_profiles:\n'
     '        - history: keep_last\n'
     '          depth: 1000\n'
     '          reliability: reliable\n'
     '          durability: volatile\n'
     '          deadline:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          lifespan:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          liveliness: automatic\n'
     '          liveliness_lease_duration:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          avoid_ros_namespace_conventions: false\n'
     '      type_description_hash: RIHS01_0000000000000000000000000000000000000000000000000000000000000000\n'
     '    message_count: 2\n'
     '  - topic_metadata:\n'
     '      name: /clock\n'
     '      type: rosgraph_msgs/msg/Clock\n'
     '      serialization_format: cdr\n'
     '      offered_qos_profiles:\n'
     '        - history: keep_last\n'
     '          depth: 1\n'
     '          reliability: best_effort\n'
     '          durability: volatile\n'
     '          deadline:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          lifespan:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          liveliness: automatic\n'
     '          liveliness_lease_duration:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          avoid_ros_namespace_conventions: false\n'
     '      type_description_hash: RIHS01_0000000000000000000000000000000000000000000000000000000000000001\n'
     '    message_count: 1\n'
     '  - topic_metadata:\n'
     '      name: diagnostics\n'
     '      type: diagnostic_msgs/msg/DiagnosticArray\n'
     '      serialization_format: cdr\n'
     '      offered_qos_profiles:\n'
     '        - history: keep_last\n'
     '          depth: 10\n'
     '          reliability: reliable\n'
     '          durability: transient_local\n'
     '          deadline:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          lifespan:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          liveliness: automatic\n'
     '          liveliness_lease_duration:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          avoid_ros_namespace_conventions: false\n'
     '      type_description_hash: RIHS01_0000000000000000000000000000000000000000000000000000000000000002\n'
     '    message_count: 1\n'
     'compression_format: ""\n'
     'compression_mode: ""\n'
     'relative_file_paths:\n'
     '  - run.mcap\n'
     'files:\n'
     '  - path: run.mcap\n'
     '    starting_time:\n'
     '      nanoseconds_since_epoch: 1700000000000000000\n'
     '    duration:\n'
     '      nanoseconds: 9999\n'
     '    message_count: 4\n'
     'custom_data:\n'
     '  scenario: period1\n'
     'ros_distro: jazzy'),
    ({'file': 'wälk 😀 #1.mcap', 'custom_data': {'recorded_by': 'biped_walker recorder_node', 'note': 'a: b\nc', 'q': '"x"'}, 'topics': [1], 'messages': [(0, 5)]},
     'version: 9\n'
     'storage_identifier: mcap\n'
     'duration:\n'
     '  nanoseconds: 0\n'
     'starting_time:\n'
     '  nanoseconds_since_epoch: 5\n'
     'message_count: 1\n'
     'topics_with_message_count:\n'
     '  - topic_metadata:\n'
     '      name: /clock\n'
     '      type: rosgraph_msgs/msg/Clock\n'
     '      serialization_format: cdr\n'
     '      offered_qos_profiles:\n'
     '        - history: keep_last\n'
     '          depth: 1\n'
     '          reliability: best_effort\n'
     '          durability: volatile\n'
     '          deadline:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          lifespan:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          liveliness: automatic\n'
     '          liveliness_lease_duration:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          avoid_ros_namespace_conventions: false\n'
     '      type_description_hash: RIHS01_0000000000000000000000000000000000000000000000000000000000000001\n'
     '    message_count: 1\n'
     'compression_format: ""\n'
     'compression_mode: ""\n'
     'relative_file_paths:\n'
     '  - "wälk 😀 #1.mcap"\n'
     'files:\n'
     '  - path: "wälk 😀 #1.mcap"\n'
     '    starting_time:\n'
     '      nanoseconds_since_epoch: 5\n'
     '    duration:\n'
     '      nanoseconds: 0\n'
     '    message_count: 1\n'
     'custom_data:\n'
     '  recorded_by: "biped_walker recorder_node"\n'
     '  note: "a: b\\nc"\n'
     '  q: "\\"x\\""\n'
     'ros_distro: jazzy'),
    ({'file': 'no_messages.mcap', 'custom_data': {}, 'topics': [2, 0], 'messages': []},
     'version: 9\n'
     'storage_identifier: mcap\n'
     'duration:\n'
     '  nanoseconds: 0\n'
     'starting_time:\n'
     '  nanoseconds_since_epoch: 9223372036854775807\n'
     'message_count: 0\n'
     'topics_with_message_count:\n'
     '  - topic_metadata:\n'
     '      name: diagnostics\n'
     '      type: diagnostic_msgs/msg/DiagnosticArray\n'
     '      serialization_format: cdr\n'
     '      offered_qos_profiles:\n'
     '        - history: keep_last\n'
     '          depth: 10\n'
     '          reliability: reliable\n'
     '          durability: transient_local\n'
     '          deadline:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          lifespan:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          liveliness: automatic\n'
     '          liveliness_lease_duration:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          avoid_ros_namespace_conventions: false\n'
     '      type_description_hash: RIHS01_0000000000000000000000000000000000000000000000000000000000000002\n'
     '    message_count: 0\n'
     '  - topic_metadata:\n'
     '      name: joint_states\n'
     '      type: sensor_msgs/msg/JointState\n'
     '      serialization_format: cdr\n'
     '      offered_qos_profiles:\n'
     '        - history: keep_last\n'
     '          depth: 1000\n'
     '          reliability: reliable\n'
     '          durability: volatile\n'
     '          deadline:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          lifespan:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          liveliness: automatic\n'
     '          liveliness_lease_duration:\n'
     '            sec: 9223372036\n'
     '            nsec: 854775807\n'
     '          avoid_ros_namespace_conventions: false\n'
     '      type_description_hash: RIHS01_0000000000000000000000000000000000000000000000000000000000000000\n'
     '    message_count: 0\n'
     'compression_format: ""\n'
     'compression_mode: ""\n'
     'relative_file_paths:\n'
     '  - no_messages.mcap\n'
     'files:\n'
     '  - path: no_messages.mcap\n'
     '    starting_time:\n'
     '      nanoseconds_since_epoch: 9223372036854775807\n'
     '    duration:\n'
     '      nanoseconds: 0\n'
     '    message_count: 0\n'
     'custom_data: ~\n'
     'ros_distro: jazzy'),
]


@pytest.mark.parametrize("tree,want", FROZEN_TREES, ids=[f"tree{i}" for i in range(len(FROZEN_TREES))])
def test_rosbag2_yaml_equals_the_hand_emitters_frozen_output(tree, want):
    assert rosbag2_yaml(tree) == want, f"PyYAML output differs for {tree!r}"


@pytest.mark.parametrize("profiles,want", FROZEN_QOS, ids=[f"qos{i}" for i in range(len(FROZEN_QOS))])
def test_qos_profiles_yaml_equals_the_frozen_output(profiles, want):
    assert qos_profiles_yaml(profiles) == want, f"offered_qos_profiles differs for {profiles!r}"


_FROZEN_TOPICS = [("joint_states", "sensor_msgs/msg/JointState", [QOS_RELIABLE]),
                  ("/clock", "rosgraph_msgs/msg/Clock", [QOS_CLOCK]),
                  ("diagnostics", "diagnostic_msgs/msg/DiagnosticArray", [QOS_DIAG])]


@pytest.mark.parametrize("case,want", FROZEN_METADATA,
                         ids=[c["file"] for c, _ in FROZEN_METADATA])
def test_serialized_metadata_equals_the_frozen_output(tmp_path, case, want):
    w = BagWriter(str(tmp_path / case["file"]), custom_data=case["custom_data"])
    ids = [w.add_topic(_FROZEN_TOPICS[i][0], _FROZEN_TOPICS[i][1],
                       offered_qos_profiles=qos_profiles_yaml(_FROZEN_TOPICS[i][2]),
                       type_hash=f"RIHS01_{i:064x}") for i in case["topics"]]
    for j, t in case["messages"]:
        w.write(ids[j], b"\x00\x01\x00\x00", t, t)
    got = w.serialized_metadata()
    w.close()
    assert got == want, "serialized_metadata differs from the frozen version-9 text"
    assert open_bag(str(tmp_path / case["file"])).metadata["rosbag2"]["serialized_metadata"] \
        == want, "the record written at close is that text"


REFERENCE_BAGS = sorted(f for f in os.listdir(os.path.join(ROOT, "bags")) if f.endswith(".mcap"))


def _qos_input(p: dict) -> dict:
    """A profile of a bag's offered_qos_profiles back as the input of qos_profiles_yaml."""
    def ns(d):
        sec_nsec = (d["sec"], d["nsec"])
        return None if sec_nsec == RMW_DURATION_INFINITE else d["sec"] * 1_000_000_000 + d["nsec"]
    return dict(history=p["history"], depth=p["depth"], reliability=p["reliability"],
                durability=p["durability"], deadline_ns=ns(p["deadline"]),
                lifespan_ns=ns(p["lifespan"]), liveliness=p["liveliness"],
                liveliness_lease_duration_ns=ns(p["liveliness_lease_duration"]),
                avoid_ros_namespace_conventions=p["avoid_ros_namespace_conventions"])


@pytest.mark.parametrize("name", REFERENCE_BAGS)
def test_reference_bags_hold_what_we_write_for_the_same_input(tmp_path, name):
    """The QoS strings and the rosbag2 record of bags/ are what the writer writes today for
    the same topics, counts, times and file name (the bags' own name: relative_file_paths)."""
    bag = open_bag(os.path.join(ROOT, "bags", name))
    for topic, t in bag.topics.items():
        profiles = [_qos_input(p) for p in yaml.safe_load(t.qos)]
        assert qos_profiles_yaml(profiles) == t.qos, f"{name} {topic}: offered_qos_profiles"
    text = bag.metadata["rosbag2"]["serialized_metadata"]
    info = yaml.safe_load(text)
    assert rosbag2_yaml(info) == text, f"{name}: the record's YAML tree is not re-dumped as is"
    assert info["relative_file_paths"] == [name], f"{name}: {info['relative_file_paths']}"
    w = BagWriter(str(tmp_path / name), custom_data=info["custom_data"])
    order = []
    for entry in info["topics_with_message_count"]:
        tm = entry["topic_metadata"]
        cid = w.add_topic(tm["name"], tm["type"], offered_qos_profiles=tm["offered_qos_profiles"],
                          type_hash=tm["type_description_hash"])
        order += [cid] * entry["message_count"]
    start = info["starting_time"]["nanoseconds_since_epoch"]
    for i, cid in enumerate(order):
        t = start + info["duration"]["nanoseconds"] if i == len(order) - 1 else start
        w.write(cid, b"\x00\x01\x00\x00", t, t)
    assert w.serialized_metadata() == text, f"{name}: serialized_metadata for the same input"
    w.close()


def test_rosbag2_metadata_record(sample):
    path, rows, _ = sample
    meta = open_bag(path).metadata["rosbag2"]
    assert list(meta) == ["serialized_metadata"], meta.keys()
    info = yaml.safe_load(meta["serialized_metadata"])
    assert list(info) == ["version", "storage_identifier", "duration", "starting_time",
                          "message_count", "topics_with_message_count", "compression_format",
                          "compression_mode", "relative_file_paths", "files", "custom_data",
                          "ros_distro"], list(info)
    assert info["version"] == 9 and info["storage_identifier"] == "mcap", info
    assert info["ros_distro"] == "jazzy", info["ros_distro"]
    assert info["message_count"] == len(rows), info["message_count"]
    assert info["starting_time"]["nanoseconds_since_epoch"] == rows[0][2], info["starting_time"]
    assert info["duration"]["nanoseconds"] == rows[-1][2] - rows[0][2], info["duration"]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in info["topics_with_message_count"]}
    assert counts == {t: sum(r[0] == t for r in rows) for t in counts}, counts
    assert len(counts) == 6, counts
    for t in info["topics_with_message_count"]:
        tm = t["topic_metadata"]
        assert list(tm) == ["name", "type", "serialization_format", "offered_qos_profiles",
                            "type_description_hash"], tm
        assert tm["serialization_format"] == "cdr", tm
        assert isinstance(tm["offered_qos_profiles"], list), "version 9: a sequence, not text"
        assert tm["offered_qos_profiles"][0]["depth"] >= 1, tm
    assert info["relative_file_paths"] == ["run.mcap"], info["relative_file_paths"]
    assert info["files"][0]["message_count"] == len(rows), info["files"]
    assert info["custom_data"] == {"scenario": "period1"}, info["custom_data"]


# -- the writer's guards ---------------------------------------------------------------------

def test_writer_never_replaces_an_existing_file_unless_asked(tmp_path):
    """Issue 10: an existing bag was silently truncated. Refused by default (O_EXCL, so two
    recorders cannot take one name); replaced with overwrite=True; a FIFO is refused even
    then (opening it would block)."""
    path = tmp_path / "old.mcap"
    path.write_bytes(b"x" * 1234)
    with pytest.raises(BagError, match=r"exists \(1,234 bytes\).*--overwrite"):
        BagWriter(str(path))
    assert path.read_bytes() == b"x" * 1234, "the refused file must be left as it was"
    with pytest.raises(BagError, match="exists"):
        check_bag_path(str(path))
    assert check_bag_path(str(path), overwrite=True) == str(path)
    with BagWriter(str(path), overwrite=True):
        pass
    assert open_bag(str(path)).message_count == 0, "replaced by a valid empty bag"
    fifo = tmp_path / "pipe.mcap"
    os.mkfifo(fifo)
    for make in (lambda: BagWriter(str(fifo), overwrite=True),
                 lambda: check_bag_path(str(fifo), overwrite=True)):
        with pytest.raises(BagError, match="not a regular file"):
            make()
    with pytest.raises(BagError, match="empty"):
        check_bag_path("")


def test_writer_refuses_bad_paths_and_options(tmp_path):
    with pytest.raises(BagError, match="directory"):
        BagWriter(str(tmp_path))
    with pytest.raises(BagError, match="does not exist"):
        BagWriter(str(tmp_path / "no" / "such" / "x.mcap"))
    with pytest.raises(BagError, match="compression"):
        BagWriter(str(tmp_path / "x.mcap"), compression="gzip")
    w = BagWriter(str(tmp_path / "y.mcap"))
    w.close()
    w.close()   # idempotent
    with pytest.raises(BagError, match="closed"):
        w.add_metadata("x", {})
    assert open_bag(str(tmp_path / "y.mcap")).message_count == 0, "an empty bag is valid"


def test_bag_module_does_not_import_rclpy():
    code = "import sys, biped_sim.bag, biped_sim.app.cli.info; print('rclpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.stdout.strip() == "False", f"rclpy imported: {out.stdout} {out.stderr}"


# -- bad bags through the CLI ----------------------------------------------------------------

def _cli(*args):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    return subprocess.run([sys.executable, "-m", "biped_sim.app.cli", "info", *args], cwd=ROOT,
                          capture_output=True, text=True, env=env, timeout=120)


def _raw_mcap(path, profile="ros2", schema_name="sensor_msgs/msg/JointState", encoding="cdr"):
    from mcap.writer import Writer
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile=profile, library="test")
        sid = w.register_schema(schema_name, "ros2msg", b"int32 x\n")
        cid = w.register_channel("joint_states", encoding, sid,
                                 {"offered_qos_profiles": "", "topic_type_hash": ""})
        w.add_message(cid, 1, b"\x00\x01\x00\x00\x05\x00\x00\x00", 1)
        w.finish()


def _make_bad(kind, tmp_path, sample_path):
    path = str(tmp_path / f"{kind}.mcap")
    data = open(sample_path, "rb").read()
    if kind == "empty":
        open(path, "wb").close()
    elif kind == "random":
        open(path, "wb").write(os.urandom(4096))
    elif kind == "truncated_middle":      # cut inside the middle chunk
        from mcap.reader import make_reader
        with open(sample_path, "rb") as f:
            chunks = make_reader(f).get_summary().chunk_indexes
        assert len(chunks) >= 3, f"the sample needs several chunks, has {len(chunks)}"
        open(path, "wb").write(data[:chunks[len(chunks) // 2].chunk_start_offset + 20])
    elif kind == "truncated_header":
        open(path, "wb").write(data[:20])
    elif kind == "profile":
        _raw_mcap(path, profile="ros1")
    elif kind == "unknown_type":
        _raw_mcap(path, schema_name="foo_msgs/msg/Bar")
    elif kind == "encoding":
        _raw_mcap(path, encoding="json")
    elif kind == "missing":
        path = str(tmp_path / "missing.mcap")
    elif kind == "directory":
        path = str(tmp_path)
    elif kind == "fifo":                    # issue 10: a FIFO and /dev/zero were "empty file"
        path = str(tmp_path / "pipe.mcap")
        os.mkfifo(path)
    elif kind == "device":
        path = "/dev/zero"
    return path


BAD = {  # kind: words the one error line must contain
    "empty": "empty file",
    "random": "not an MCAP file",
    "truncated_header": "truncated inside the MCAP header",
    "profile": "'ros1'; accepted: 'ros2'",
    "unknown_type": "unknown message type 'foo_msgs/msg/Bar'",
    "encoding": "'json'; accepted: 'cdr'",
    "missing": "no such file",
    "directory": "is a directory",
    "fifo": "not a regular file (a FIFO, a socket or a device)",
    "device": "/dev/zero: not a regular file",
}


@pytest.mark.parametrize("kind", sorted(BAD))
def test_bad_bag_is_one_line_and_exit_2(kind, tmp_path):
    sample_path = str(tmp_path / "good.mcap")
    _write_sample(sample_path, chunk_size=256)
    path = _make_bad(kind, tmp_path, sample_path)
    out = _cli(path)
    assert out.returncode == 2, f"{kind}: exit {out.returncode}; {out.stderr}"
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, f"{kind}: stderr is not one line: {out.stderr!r}"
    assert "Traceback" not in out.stderr, out.stderr
    assert lines[0].startswith("biped-walk info: error: "), lines[0]
    assert BAD[kind] in lines[0], f"{kind}: {lines[0]!r} lacks {BAD[kind]!r}"
    assert out.stdout == "", f"{kind}: nothing on stdout: {out.stdout!r}"


def test_truncated_in_the_middle_is_recovered(tmp_path):
    good = str(tmp_path / "good.mcap")
    rows, _ = _write_sample(good, chunk_size=256)
    path = _make_bad("truncated_middle", tmp_path, good)
    out = _cli(path)
    assert out.returncode == 0, f"exit {out.returncode}: {out.stderr}"
    assert "truncated at byte" in out.stdout and "Recovered" in out.stdout, out.stdout
    bag = open_bag(path)
    assert bag.recovered and "no summary" in bag.recovery_note, bag.recovery_note
    got = list(iter_messages(bag))
    assert 0 < len(got) < len(rows), f"{len(got)} of {len(rows)} recovered"
    assert got == rows[:len(got)], "the recovered messages are a prefix of those written"
    assert bag.message_count == len(got), (bag.message_count, len(got))
    js = _cli(path, "--json")
    assert js.returncode == 0 and '"recovered": true' in js.stdout, js.stdout[:300]


def test_info_prints_what_ros2_bag_info_prints(sample):
    path, rows, _ = sample
    out = _cli(path)
    assert out.returncode == 0, out.stderr
    for word in ("Files:", "Bag size:", "Duration:", "Start:", "End:", f"Messages:         "
                 f"{len(rows)}", "sensor_msgs/msg/JointState", "best_effort, volatile, keep_last 1",
                 "reliable, transient_local, keep_last 10", "strike_angle", "2023-11-14T22:13:20"):
        assert word in out.stdout, f"{word!r} missing from:\n{out.stdout}"
    import json
    j = json.loads(_cli(path, "--json").stdout)
    assert j["message_count"] == len(rows) and j["parameters"]["a"] == "119.7", j
    assert {t["topic"]: t["count"] for t in j["topics"]}["diagnostics"] == 2, j["topics"]


# -- a recorder killed mid-run ---------------------------------------------------------------

WRITER_SCRIPT = textwrap.dedent("""
    import struct, sys
    from biped_sim.bag.qos import qos_profiles_yaml
    from biped_sim.bag.writer import BagWriter
    w = BagWriter(sys.argv[1], chunk_size=2048)
    q = qos_profiles_yaml([dict(history="keep_last", depth=10, reliability="reliable")])
    a = w.add_topic("joint_states", "sensor_msgs/msg/JointState", offered_qos_profiles=q,
                    type_hash="")
    b = w.add_topic("/clock", "rosgraph_msgs/msg/Clock", offered_qos_profiles=q, type_hash="")
    i = 0
    while True:
        w.write(a if i % 3 else b, struct.pack("<Q", i) * (1 + i % 7), 10 * i + 5, 10 * i)
        i += 1
        if i == 2000:
            print("ready", flush=True)
""")


def test_sigkill_leaves_a_recoverable_prefix(tmp_path):
    path = str(tmp_path / "killed.mcap")
    env = dict(os.environ, PYTHONPATH=ROOT)
    proc = subprocess.Popen([sys.executable, "-c", WRITER_SCRIPT, path], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.strip() == "ready", f"writer did not start: {line!r} {proc.stderr.read()}"
        deadline = time.monotonic() + 30
        while os.path.getsize(path) < 64 * 1024 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL, f"writer ended with {proc.returncode}"
    bag = open_bag(path)
    assert bag.recovered, "no footer after SIGKILL: read by streaming"
    assert bag.message_count > 0, "chunks written before the kill are readable"
    assert "truncated at byte" in bag.recovery_note, bag.recovery_note
    n = 0
    for i, (topic, type_name, log, pub, data) in enumerate(iter_messages(bag)):
        assert topic == ("joint_states" if i % 3 else "/clock"), f"message {i}: topic {topic}"
        assert (log, pub) == (10 * i + 5, 10 * i), f"message {i}: times {log}, {pub}"
        assert data == struct.pack("<Q", i) * (1 + i % 7), f"message {i}: bytes differ"
        n += 1
    assert n == bag.message_count, f"iterated {n}, counted {bag.message_count}"
    assert sum(t.count for t in bag.topics.values()) == n, bag.topics


# -- chunks written out by age (max_chunk_age): a SIGKILL loses about a second at most --------

class _FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _on_disk(path) -> list:
    """What a reader recovers from ``path`` as it is now (no footer yet: the recovery pass)."""
    bag = open_bag(path)
    assert bag.recovered, "an open writer has written no footer"
    return [(log, data) for _t, _ty, log, _pub, data in iter_messages(bag)]


def test_a_chunk_is_written_out_by_age_on_write_and_on_tick(tmp_path):
    path, clock = str(tmp_path / "age.mcap"), _FakeClock()
    w = BagWriter(path, chunk_size=1 << 20, max_chunk_age=1.0, clock=clock)
    cid = w.add_topic("/clock", "rosgraph_msgs/msg/Clock", offered_qos_profiles="", type_hash="")
    msg = b"\x00\x01\x00\x00" + bytes(8)
    for i, t in enumerate((0.0, 0.5, 0.999)):
        clock.t = 100.0 + t
        w.write(cid, msg, i + 1, i + 1)
    assert _on_disk(path) == [], "younger than max_chunk_age: still in the open chunk"
    clock.t = 101.0
    w.write(cid, msg, 4, 4)               # the chunk's first message is 1.0 s old: out it goes
    assert [log for log, _ in _on_disk(path)] == [1, 2, 3, 4], "the chunk written on write"
    assert w.chunks_by_age == 1, w.chunks_by_age
    assert not w.tick(), "no open chunk: nothing to write"
    clock.t = 105.0
    w.write(cid, msg, 5, 5)               # a new chunk opens at 105.0
    clock.t = 105.9
    assert not w.tick() and len(_on_disk(path)) == 4, "0.9 s old: kept"
    clock.t = 106.0
    assert w.tick(), "1.0 s old at a tick: written out with no message arriving"
    assert [log for log, _ in _on_disk(path)] == [1, 2, 3, 4, 5], "the chunk written on tick"
    assert w.chunks_by_age == 2, w.chunks_by_age
    w.close()
    assert not w.tick(), "a closed writer does nothing"
    bag = open_bag(path)
    assert not bag.recovered and bag.message_count == 5, (bag.recovered, bag.message_count)


def test_messages_written_over_more_than_a_second_are_on_disk_before_close(tmp_path):
    """The real clock: messages written over 1.2 s (> max_chunk_age = 1.0 s, the default)."""
    path = str(tmp_path / "slow.mcap")
    w = BagWriter(path)
    cid = w.add_topic("/clock", "rosgraph_msgs/msg/Clock", offered_qos_profiles="", type_hash="")
    start, i = time.monotonic(), 0
    while time.monotonic() - start < 1.2:
        w.write(cid, b"\x00\x01\x00\x00" + struct.pack("<Q", i), 10 + i, 10 + i)
        i += 1
        time.sleep(0.02)
    got = _on_disk(path)
    assert len(got) >= 1 and got[0] == (10, b"\x00\x01\x00\x00" + struct.pack("<Q", 0)), \
        f"the first message is not on disk before close: {len(got)} of {i}"
    assert [log for log, _ in got] == list(range(10, 10 + len(got))), "a prefix, in order"
    w.close()
    assert open_bag(path).message_count == i, "all of them after close"


TICKING_WRITER = textwrap.dedent("""
    import struct, sys, time
    from biped_sim.bag.writer import BagWriter
    w = BagWriter(sys.argv[1], max_chunk_age=0.2)
    a = w.add_topic("/clock", "rosgraph_msgs/msg/Clock", offered_qos_profiles="", type_hash="")
    for i in range(25):
        w.write(a, b"\\x00\\x01\\x00\\x00" + struct.pack("<Q", i), 1000 + i, 1000 + i)
    print("written", flush=True)
    while True:                 # no more messages: only the recorder's periodic tick
        w.tick()
        time.sleep(0.02)
""")


def test_sigkill_after_a_quiet_spell_loses_nothing_older_than_max_chunk_age(tmp_path):
    path = str(tmp_path / "quiet.mcap")
    env = dict(os.environ, PYTHONPATH=ROOT)
    proc = subprocess.Popen([sys.executable, "-c", TICKING_WRITER, path], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.strip() == "written", f"writer did not start: {line!r} {proc.stderr.read()}"
        deadline = time.monotonic() + 30
        while open_bag(path).message_count < 25 and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL, f"writer ended with {proc.returncode}"
    bag = open_bag(path)
    assert bag.recovered, "no footer after SIGKILL"
    got = [(log, data) for _t, _ty, log, _pub, data in iter_messages(bag)]
    assert got == [(1000 + i, b"\x00\x01\x00\x00" + struct.pack("<Q", i)) for i in range(25)], \
        f"{len(got)} of 25 messages survived the kill"


def test_max_chunk_age_must_be_positive(tmp_path):
    for bad in (0, -1.0, True, "1"):
        with pytest.raises(BagError, match="max_chunk_age"):
            BagWriter(str(tmp_path / "x.mcap"), max_chunk_age=bad)


def test_negative_times_are_refused(tmp_path):
    with BagWriter(str(tmp_path / "neg.mcap")) as w:
        cid = w.add_topic("/clock", "rosgraph_msgs/msg/Clock", offered_qos_profiles="",
                          type_hash="")
        with pytest.raises(BagError, match=">= 0"):
            w.write(cid, b"\x00\x01\x00\x00" + bytes(8), -1, 0)
    assert open_bag(str(tmp_path / "neg.mcap")).message_count == 0, "nothing was written"


# -- corrupt chunks (issue 10: CRCs were never checked) ------------------------------------------

def _chunk_spans(path):
    """(offset, length) of every chunk, from the summary."""
    return open_bag(path)._chunks


def _flip(path, pos, out):
    data = bytearray(open(path, "rb").read())
    data[pos] ^= 0x5A
    open(out, "wb").write(bytes(data))
    return out


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_a_corrupt_chunk_is_refused_by_name_or_skipped_with_a_note(tmp_path, compression):
    """A byte flipped inside the second chunk's data: reading it is a BagError naming the
    chunk by its byte offset (no zstd traceback, no silent short read); with skip_corrupt the
    other chunks' messages come through unchanged and the skipped chunk is named."""
    from biped_sim.bag.reader import check_chunks
    path = str(tmp_path / "good.mcap")
    rows, _ = _write_sample(path, compression=compression, chunk_size=2048)
    spans = _chunk_spans(path)
    assert len(spans) >= 3, spans
    offset, length = spans[1]
    bad = _flip(path, offset + length - 20, str(tmp_path / "bad.mcap"))
    with pytest.raises(BagError, match=f"chunk at byte {offset} .*--skip-corrupt"):
        list(iter_messages(bad))
    with pytest.raises(BagError, match=f"chunk at byte {offset}"):
        check_chunks(open_bag(bad))
    bag = open_bag(bad, skip_corrupt=True)
    assert len(check_chunks(bag)) == 1 and str(offset) in bag.skipped[0], bag.skipped
    got = list(iter_messages(bag))
    assert 0 < len(got) < len(rows) and set(got) <= set(rows), (len(got), len(rows))
    assert len(bag.skipped) == 1, "a chunk met again is noted once"


def test_every_flipped_byte_of_a_chunk_is_caught_or_harmless(tmp_path):
    """30 single-byte flips spread over the chunks of a zstd bag: each read either raises a
    one-line BagError or returns exactly the written rows (a flip in a field the messages do
    not depend on); never another exception, never fewer or different messages."""
    path = str(tmp_path / "good.mcap")
    rows, _ = _write_sample(path, chunk_size=2048)
    spans = _chunk_spans(path)
    positions = [o + 9 + (i * 37) % (ln - 9) for i, (o, ln) in
                 enumerate(spans * (30 // len(spans) + 1))][:30]
    caught = 0
    for pos in positions:
        bad = _flip(path, pos, str(tmp_path / "bad.mcap"))
        try:
            got = list(iter_messages(bad))
        except BagError as exc:
            caught += 1
            assert "\n" not in str(exc), exc
            continue
        assert got == rows, f"flip at byte {pos}: {len(got)} rows, not the written {len(rows)}"
    assert caught >= 20, f"only {caught} of 30 flips detected"


def test_a_full_disk_is_one_bag_error_and_the_written_chunks_stay_readable(tmp_path,
                                                                             monkeypatch):
    """Issue 10: ENOSPC while recording gave two chained OSError tracebacks. Now the first
    failing write is a BagError naming the file, the byte and the reason; every later write
    and close() repeat it (nothing half-written after it); the chunks written before it are
    read back as a recovered bag."""
    import errno
    from rclpy.serialization import serialize_message
    path = str(tmp_path / "full.mcap")
    w = BagWriter(path, chunk_size=512)
    real_write, budget = os.write, [4000]

    def write(fd, data):
        if fd != w._fd:
            return real_write(fd, data)
        if budget[0] <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = min(len(data), budget[0])
        budget[0] -= n
        return real_write(fd, bytes(data[:n]))

    monkeypatch.setattr(os, "write", write)
    ids, failed_at = {}, None
    for i, (topic, type_name, qos, msg) in enumerate(_messages()):
        if topic not in ids:
            ids[topic] = w.add_topic(topic, type_name, offered_qos_profiles=qos_profiles_yaml([qos]),
                                     type_hash=f"RIHS01_{'0' * 63}{len(ids)}")
        try:
            w.write(ids[topic], serialize_message(msg), 10**18 + i, 10**18 + i)
        except BagError as exc:
            failed_at = i
            assert "No space left on device" in str(exc) and path in str(exc), exc
            break
    assert failed_at is not None, "the budget was never reached: no test"
    with pytest.raises(BagError, match="No space left"):
        w.write(ids[topic], b"\0" * 8, 10**18 + 10**6, 10**18)
    with pytest.raises(BagError, match="No space left"):
        w.close()
    monkeypatch.undo()
    bag = open_bag(path)
    assert bag.recovered and 0 < bag.message_count <= failed_at, (bag.message_count, failed_at)
    assert len(list(iter_messages(bag))) == bag.message_count


def test_threads_read_zstd_chunks_at_once():
    """Four threads of one process decompress zstd chunks through the reader at once (as
    tests/e2e/test_foreign_readers.py reads four bags): every chunk comes out whole. With one
    ZstdDecompressor shared by all threads (not thread-safe: it decompresses without the GIL)
    this child aborted or got corrupt bytes in 3 runs of 3, and the suite's own process died
    of SIGSEGV. In a child process, so that a crash cannot take the suite with it."""
    code = textwrap.dedent(f"""
        import os, sys, threading
        sys.path.insert(0, {ROOT!r})
        import zstandard
        from biped_sim.bag import reader
        raw = [os.urandom(64) * 4000 + bytes(range(256)) * 400 for _ in range(4)]
        blobs = [(zstandard.ZstdCompressor(level=3).compress(r), r) for r in raw]
        bad = []
        def work(i):
            for n in range(300):
                packed, whole = blobs[(i + n) % len(blobs)]
                try:
                    if reader._decompress("zstd", packed, len(whole)) != whole:
                        bad.append("wrong bytes")
                except Exception as exc:
                    bad.append(repr(exc))
        threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        print(len(bad), bad[:2])
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
    assert r.stdout.startswith("0 []"), r.stdout


def _bag_written(path, appender: bool, compression: str, clock) -> bytes:
    """One bag of 3 channels, log times out of order, empty to 3 kB messages, chunks of
    about 4 kB (many chunk ends), a chunk aged out half-way: with the writer's fast message
    appender or with mcap's own ``Writer.add_message``."""
    import random
    rng = random.Random(7)
    w = BagWriter(path, chunk_size=4096, compression=compression, clock=clock)
    if not appender:
        w._append = None
    cids = [w.add_topic(t, "rosgraph_msgs/msg/Clock", offered_qos_profiles="", type_hash="")
            for t in ("/a", "/b", "/c")]
    for i in range(3000):
        if i == 1500:
            clock.t += 2.0                  # the open chunk ages out on this write
        size = rng.choice((0, 1, 13, 120, 3000))
        # log times step back, repeat and step on by one (each comparison of the times)
        w.write(rng.choice(cids), rng.randbytes(size), 10_000 + i + rng.choice((-3, -1, 0, 1, 2)),
                rng.randrange(1 << 40))
    w.close()
    with open(path, "rb") as f:
        return f.read()


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_the_message_appender_writes_what_mcap_writes(tmp_path, compression):
    """The hand-written message append (``writer._MessageAppender``) against the library it
    replaces: byte-identical bags (records, chunk ends, message indexes, statistics, CRCs),
    and the fast path is the one in use with the pinned mcap (requirements.txt)."""
    import mcap
    (tmp_path / "lib").mkdir()
    (tmp_path / "fast").mkdir()
    probe = BagWriter(str(tmp_path / "probe.mcap"))
    assert (probe._append is not None) == (mcap.__version__ == "1.6.0"), mcap.__version__
    probe.close()
    assert mcap.__version__ == "1.6.0", "requirements.txt pins mcap 1.6.0: re-check the appender"
    lib = _bag_written(str(tmp_path / "lib" / "x.mcap"), False, compression, _FakeClock())
    fast = _bag_written(str(tmp_path / "fast" / "x.mcap"), True, compression, _FakeClock())
    assert len(lib) > 100_000 and lib == fast, (len(lib), len(fast))
    bag = open_bag(str(tmp_path / "fast" / "x.mcap"))
    assert not bag.recovered and bag.message_count == 3000, (bag.recovered, bag.message_count)
