"""formation_ctrl.recording.bag_io without ROS: writing, reading, message types and repair of bags.

Messages are serialized with rosbags (no rclpy); every bag is also opened with the independent
readers (rosbags' rosbag2 reader, the mcap library with mcap-ros2-support's decoder).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype

from formation_ctrl.recording import bag_io
from formation_ctrl.recording.errors import BagError

ROOT = Path(__file__).resolve().parents[2]
MSG_DIR = ROOT / 'src' / 'formation_msgs' / 'msg'
_DTYPES = {'float64': np.float64, 'float32': np.float32, 'uint8': np.uint8, 'int32': np.int32}


def typestore() -> Any:
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for path in sorted(MSG_DIR.glob('*.msg')):
        types.update(get_types_from_msg(path.read_text(), f'formation_msgs/msg/{path.stem}'))
    store.register(types)
    return store


STORE = typestore()


def build(type_name: str, **values: Any) -> Any:
    """A rosbags message of ``type_name`` with default (zero) fields, overridden by ``values``."""
    kwargs: dict[str, Any] = {}
    for name, (kind, arg) in STORE.fielddefs[type_name][1]:
        if name in values:
            kwargs[name] = values[name]
        elif kind == Nodetype.NAME:
            kwargs[name] = build(arg)
        elif kind == Nodetype.BASE:
            base = arg[0]
            kwargs[name] = '' if base == 'string' else False if base == 'bool' else 0
        else:
            (_, (base, _)), count = arg
            kwargs[name] = np.zeros(count if kind == Nodetype.ARRAY else 0, dtype=_DTYPES[base])
    return STORE.types[type_name](**kwargs)


def header(t_ns: int, frame: str = 'world') -> Any:
    stamp = build('builtin_interfaces/msg/Time', sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    return build('std_msgs/msg/Header', stamp=stamp, frame_id=frame)


def cdr(msg: Any, type_name: str) -> bytes:
    return bytes(STORE.serialize_cdr(msg, type_name))


def tracking_error(i: int, k: int, t_ns: int, ex: float, ey: float, theta_e: float) -> bytes:
    msg = build(
        'formation_msgs/msg/TrackingError',
        header=header(t_ns),
        robot_id=i,
        step=k,
        ex=ex,
        ey=ey,
        theta_e=theta_e,
    )
    return cdr(msg, 'formation_msgs/msg/TrackingError')


def odometry(i: int, t_ns: int, pose: np.ndarray) -> bytes:
    point = build('geometry_msgs/msg/Point', x=float(pose[0]), y=float(pose[1]))
    half = 0.5 * float(pose[2])
    quat = build('geometry_msgs/msg/Quaternion', z=math.sin(half), w=math.cos(half))
    pose_msg = build(
        'geometry_msgs/msg/PoseWithCovariance',
        pose=build('geometry_msgs/msg/Pose', position=point, orientation=quat),
    )
    msg = build(
        'nav_msgs/msg/Odometry',
        header=header(t_ns),
        child_frame_id=f'robot{i}/base_link',
        pose=pose_msg,
    )
    return cdr(msg, 'nav_msgs/msg/Odometry')


def status(i: int, k: int, t_ns: int, v: float, omega: float, share: float) -> bytes:
    msg = build(
        'formation_msgs/msg/ControllerStatus',
        header=header(t_ns),
        robot_id=i,
        step=k,
        v=v,
        omega=omega,
        lyapunov_share=share,
    )
    return cdr(msg, 'formation_msgs/msg/ControllerStatus')


def clock(t_ns: int) -> bytes:
    stamp = build('builtin_interfaces/msg/Time', sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    return cdr(build('rosgraph_msgs/msg/Clock', clock=stamp), 'rosgraph_msgs/msg/Clock')


def twist(v: float) -> bytes:
    msg = build('geometry_msgs/msg/Twist', linear=build('geometry_msgs/msg/Vector3', x=v))
    return cdr(msg, 'geometry_msgs/msg/Twist')


def perturbation_event(i: int, k: int, t_ns: int, dx: float, dy: float) -> bytes:
    msg = build(
        'formation_msgs/msg/PerturbationEvent',
        header=header(t_ns),
        robot_id=i,
        step=k,
        dx=dx,
        dy=dy,
        source='scheduled',
    )
    return cdr(msg, 'formation_msgs/msg/PerturbationEvent')


def small_bag(path: Path, steps: int = 50, flush_every: int = 0, **kwargs: Any) -> dict[str, int]:
    """A bag with /clock, /robot1/tracking_error and /robot1/cmd_vel; returns the counts."""
    writer = bag_io.BagWriter(path, bag_io.MessageTypes(), {'scenario_name': 'unit'}, **kwargs)
    writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock', [bag_io.CLOCK_QOS_SPEC])
    writer.add_topic('/robot1/tracking_error', 'formation_msgs/msg/TrackingError')
    writer.add_topic('/robot1/cmd_vel', 'geometry_msgs/msg/Twist', [bag_io.STACK_QOS_SPEC])
    writer.add_topic('/robot1/status', 'formation_msgs/msg/ControllerStatus')
    for k in range(steps):
        t_ns = k * 5_000_000
        writer.write('/clock', clock(t_ns), t_ns, 10 + k)
        writer.write('/robot1/tracking_error', tracking_error(1, k, t_ns, 0.1, 0.2, 0.3), t_ns, k)
        writer.write('/robot1/cmd_vel', twist(0.5), t_ns, k)
        if flush_every and k % flush_every == flush_every - 1:
            writer.flush()
    return writer.close()


def test_a_written_bag_opens_in_every_reader_with_its_counts_types_and_custom_data(tmp_path):
    counts = small_bag(tmp_path / 'b', steps=40)
    assert counts == {
        '/clock': 40,
        '/robot1/tracking_error': 40,
        '/robot1/cmd_vel': 40,
        '/robot1/status': 0,
    }
    info = bag_io.open_bag(tmp_path / 'b')
    assert info.mcap_path == tmp_path / 'b' / 'b_0.mcap'
    assert info.message_count == 120
    assert (info.start_ns, info.end_ns) == (0, 39 * 5_000_000)
    assert info.topics['/robot1/tracking_error'].type_name == 'formation_msgs/msg/TrackingError'
    assert info.topics['/robot1/status'].count == 0  # declared, never published
    assert info.topics['/clock'].offered_qos == (bag_io.CLOCK_QOS_SPEC,)
    assert info.custom_data == {'scenario_name': 'unit'}
    with Reader(tmp_path / 'b') as bag:
        assert bag.message_count == 120
        assert {c.topic: c.msgcount for c in bag.connections}['/clock'] == 40
        durability = {
            c.topic: c.ext.offered_qos_profiles[0].durability.name for c in bag.connections
        }
        assert durability['/robot1/cmd_vel'] == 'TRANSIENT_LOCAL'
    with open(info.mcap_path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = [(c.topic, m) for _, c, _, m in reader.iter_decoded_messages()]
        names = {m.name for m in reader.iter_metadata()}
    assert len(decoded) == 120 and names == {'formation_ctrl', 'rosbag2'}
    assert decoded[1][1].ex == 0.1
    report = json.loads((tmp_path / 'b' / 'counts.json').read_text())
    assert report['closed_cleanly'] and report['total'] == 120


def test_messages_come_back_in_log_time_order_ties_in_write_order(tmp_path):
    writer = bag_io.BagWriter(tmp_path / 'b', bag_io.MessageTypes())
    writer.add_topic('/a', 'rosgraph_msgs/msg/Clock')
    writer.add_topic('/b', 'rosgraph_msgs/msg/Clock')
    plan = [('/a', 30), ('/b', 10), ('/a', 10), ('/b', 20), ('/a', 20), ('/b', 10)]
    for n, (topic, t) in enumerate(plan):
        writer.write(topic, clock(n), t, 0)
        writer.flush()  # one chunk per message: ordering has to use the index
    writer.close()
    got = [(m.topic, m.log_time, m.data) for m in bag_io.read_messages(tmp_path / 'b')]
    order = sorted(range(len(plan)), key=lambda n: (plan[n][1], n))
    assert got == [(plan[n][0], plan[n][1], clock(n)) for n in order]
    only_b = list(bag_io.read_messages(tmp_path / 'b', topics=['/b'], start_ns=15))
    assert [m.log_time for m in only_b] == [20]


def test_stamps_are_read_from_the_cdr_bytes_in_either_byte_order():
    data = tracking_error(2, 7, 12_345_678_901, 0.0, 0.0, 0.0)
    assert bag_io.stamp_ns(data) == 12_345_678_901
    big = bytes(STORE.serialize_cdr(build('rosgraph_msgs/msg/Clock'), 'rosgraph_msgs/msg/Clock'))
    big = b'\x00\x00' + big[2:4] + (3).to_bytes(4, 'big', signed=True) + (9).to_bytes(4, 'big')
    assert bag_io.stamp_ns(big) == 3_000_000_009
    with pytest.raises(BagError, match='too short'):
        bag_io.stamp_ns(b'\x00\x01\x00\x00')


def test_message_types_know_stamps_definitions_and_the_jazzy_type_hashes():
    types = bag_io.MessageTypes()
    assert types.has_stamp('formation_msgs/msg/TrackingError')
    assert types.has_stamp('nav_msgs/msg/Odometry')
    assert types.has_stamp('rosgraph_msgs/msg/Clock')
    assert not types.has_stamp('geometry_msgs/msg/Twist')
    definition = types.definition('formation_msgs/msg/ControllerStatus')
    assert definition.startswith('std_msgs/Header header\n')
    assert '\nMSG: builtin_interfaces/Time\n' in definition
    hashes = ROOT / 'install' / 'formation_msgs' / 'share' / 'formation_msgs' / 'msg'
    if (hashes / 'TrackingError.json').is_file():
        expected = json.loads((hashes / 'TrackingError.json').read_text())
        wanted = expected['type_hashes'][0]['hash_string']
        assert types.type_hash('formation_msgs/msg/TrackingError') == wanted
    with pytest.raises(BagError, match='no_pkg/msg/Nothing'):
        types.definition('no_pkg/msg/Nothing')


def test_message_types_find_a_custom_package_and_its_dependencies(tmp_path):
    (tmp_path / 'my_pkg' / 'msg').mkdir(parents=True)
    (tmp_path / 'my_pkg' / 'msg' / 'Inner.msg').write_text('float64 value\n')
    (tmp_path / 'my_pkg' / 'msg' / 'Outer.msg').write_text(
        'builtin_interfaces/Time stamp\nmy_pkg/Inner[2] pair\n'
    )
    types = bag_io.MessageTypes([tmp_path])
    assert types.has_stamp('my_pkg/msg/Outer')
    assert 'MSG: my_pkg/Inner' in types.definition('my_pkg/msg/Outer')


def test_qos_profiles_round_trip_through_the_rosbag2_yaml():
    text = bag_io.qos_yaml([bag_io.STACK_QOS_SPEC, bag_io.CLOCK_QOS_SPEC])
    assert bag_io.parse_qos_yaml(text) == [bag_io.STACK_QOS_SPEC, bag_io.CLOCK_QOS_SPEC]
    old = [{'history': 1, 'depth': 5, 'reliability': 2, 'durability': 1}]
    assert bag_io.parse_qos_yaml(old) == [
        bag_io.QosSpec('best_effort', 'transient_local', 'keep_last', 5)
    ]
    assert bag_io.parse_qos_yaml('') == []
    with pytest.raises(BagError):
        bag_io.parse_qos_yaml('just text')


def test_stack_topics_and_types():
    topics = bag_io.stack_topics([1, 2])
    assert len(topics) == 3 + 2 * 5
    assert topics['/robot2/step_cmd'] == 'formation_msgs/msg/StepCommand'
    assert bag_io.stack_type('/robot17/odom') == 'nav_msgs/msg/Odometry'
    assert bag_io.stack_type('/robot1/unknown') is None
    assert bag_io.stack_qos('/clock').durability == 'volatile'
    assert bag_io.stack_qos('/robot1/odom').durability == 'transient_local'


def test_the_writer_refuses_an_existing_bag_and_unknown_compression(tmp_path):
    small_bag(tmp_path / 'b', steps=1)
    with pytest.raises(BagError, match='already exists'):
        bag_io.BagWriter(tmp_path / 'b', bag_io.MessageTypes())
    with pytest.raises(BagError, match='zstd'):
        bag_io.BagWriter(tmp_path / 'c', bag_io.MessageTypes(), compression='zstd')
    (tmp_path / 'logs').mkdir()
    (tmp_path / 'logs' / 'recorder.log').write_text('a log may be there already\n')
    bag_io.BagWriter(tmp_path / 'logs', bag_io.MessageTypes()).close()
    assert bag_io.open_bag(tmp_path / 'logs').message_count == 0


def test_lz4_chunks_open_in_every_reader(tmp_path):
    small_bag(tmp_path / 'b', steps=30, compression='lz4', flush_every=7)
    with Reader(tmp_path / 'b') as bag:
        assert sum(1 for _ in bag.messages()) == 90
    with open(tmp_path / 'b' / 'b_0.mcap', 'rb') as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) == 90


def killed_bag(path: Path, steps: int, flush_every: int) -> bag_io.BagWriter:
    """A bag whose writer flushed every ``flush_every`` steps and was then never closed."""
    writer = bag_io.BagWriter(path, bag_io.MessageTypes(), {'code_version': 'abc123'})
    writer.add_topic('/robot1/tracking_error', 'formation_msgs/msg/TrackingError')
    writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    for k in range(steps):
        writer.write('/robot1/tracking_error', tracking_error(1, k, k, 0.0, 0.0, 0.0), k, k)
        writer.write('/clock', clock(k), k, k)
        if k % flush_every == flush_every - 1:
            writer.flush()
    return writer


def test_an_unclosed_bag_asks_for_repair_and_repair_keeps_every_flushed_chunk(tmp_path):
    killed_bag(tmp_path / 'b', steps=95, flush_every=10)  # 9 chunks on disk, 5 steps in memory
    with pytest.raises(BagError, match='bag_repair.sh'):
        bag_io.open_bag(tmp_path / 'b')
    report = bag_io.repair_bag(tmp_path / 'b')
    assert not report.was_complete
    assert report.messages == 180 and report.chunks == 9
    assert report.counts == {'/robot1/tracking_error': 90, '/clock': 90}
    assert report.backup is not None and report.backup.is_file()
    info = bag_io.open_bag(tmp_path / 'b')
    assert info.custom_data == {'code_version': 'abc123', 'repaired': 'true'}
    with Reader(tmp_path / 'b') as bag:
        assert bag.message_count == 180
    steps = [m.log_time for m in bag_io.read_messages(info, ['/clock'])]
    assert steps == list(range(90))
    meta = yaml.safe_load((tmp_path / 'b' / 'metadata.yaml').read_text())
    assert meta['rosbag2_bagfile_information']['message_count'] == 180
    again = bag_io.repair_bag(tmp_path / 'b')
    assert again.was_complete and again.messages == 180


@pytest.mark.parametrize('cut', [1, 7, 100, 1000, 5000])
def test_repair_survives_a_file_cut_anywhere(tmp_path, cut):
    writer = killed_bag(tmp_path / 'b', steps=100, flush_every=10)
    data = writer.mcap_path.read_bytes()
    target = tmp_path / 'cut' / 'cut_0.mcap'
    target.parent.mkdir()
    target.write_bytes(data[: len(data) - cut])
    report = bag_io.repair_bag(target.parent)
    assert report.messages % 20 == 0 and report.messages <= 200
    assert report.messages >= 200 - 20 * (1 + cut // 700)
    assert bag_io.open_bag(target.parent).message_count == report.messages


def test_repair_rebuilds_a_missing_metadata_file_and_rejects_garbage(tmp_path):
    small_bag(tmp_path / 'b', steps=5)
    (tmp_path / 'b' / 'metadata.yaml').unlink()
    report = bag_io.repair_bag(tmp_path / 'b')
    assert report.was_complete and report.messages == 15
    assert not list((tmp_path / 'b').glob('*.truncated'))
    assert bag_io.open_bag(tmp_path / 'b').message_count == 15
    (tmp_path / 'g').mkdir()
    (tmp_path / 'g' / 'g_0.mcap').write_bytes(b'not an mcap file at all')
    with pytest.raises(BagError):
        bag_io.repair_bag(tmp_path / 'g')
    with pytest.raises(BagError, match='no bag'):
        bag_io.open_bag(tmp_path / 'missing')


def test_the_decoder_uses_the_definitions_stored_in_the_bag(tmp_path):
    small_bag(tmp_path / 'b', steps=3)
    info = bag_io.open_bag(tmp_path / 'b')
    decoder = bag_io.MessageDecoder(info)
    first = next(bag_io.read_messages(info, ['/robot1/tracking_error']))
    msg = decoder.decode(first.data, first.type_name)
    assert (msg.robot_id, msg.ex, msg.ey, msg.theta_e) == (1, 0.1, 0.2, 0.3)
