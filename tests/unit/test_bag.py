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
from biped_sim.bag.writer import BagWriter
from biped_sim.bag.schema import _PRIMITIVES, find_msg_file, schema_text
from biped_sim.bag.reader import iter_messages, open_bag
from biped_sim.bag.qos import qos_profiles_yaml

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
        assert yaml.safe_load(tm["offered_qos_profiles"])[0]["depth"] >= 1, tm
    assert info["relative_file_paths"] == ["run.mcap"], info["relative_file_paths"]
    assert info["files"][0]["message_count"] == len(rows), info["files"]
    assert info["custom_data"] == {"scenario": "period1"}, info["custom_data"]


# -- the writer's guards ---------------------------------------------------------------------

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


def test_negative_times_are_refused(tmp_path):
    with BagWriter(str(tmp_path / "neg.mcap")) as w:
        cid = w.add_topic("/clock", "rosgraph_msgs/msg/Clock", offered_qos_profiles="",
                          type_hash="")
        with pytest.raises(BagError, match=">= 0"):
            w.write(cid, b"\x00\x01\x00\x00" + bytes(8), -1, 0)
    assert open_bag(str(tmp_path / "neg.mcap")).message_count == 0, "nothing was written"
