"""formation_ctrl.recording.types: stamps from CDR bytes, definitions and hashes of types."""

from __future__ import annotations

import json

import pytest

from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.types import MessageTypes, stamp_ns

from .bag_helpers import ROOT, STORE, build, tracking_error


def test_stamps_are_read_from_the_cdr_bytes_in_either_byte_order():
    data = tracking_error(2, 7, 12_345_678_901, 0.0, 0.0, 0.0)
    assert stamp_ns(data) == 12_345_678_901
    big = bytes(STORE.serialize_cdr(build('rosgraph_msgs/msg/Clock'), 'rosgraph_msgs/msg/Clock'))
    big = b'\x00\x00' + big[2:4] + (3).to_bytes(4, 'big', signed=True) + (9).to_bytes(4, 'big')
    assert stamp_ns(big) == 3_000_000_009
    with pytest.raises(BagError, match='too short'):
        stamp_ns(b'\x00\x01\x00\x00')


def test_message_types_know_stamps_definitions_and_the_jazzy_type_hashes():
    types = MessageTypes()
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
    (tmp_path / 'my_pkg' / 'msg' / 'Leaf.msg').write_text('int32 n\n')
    (tmp_path / 'my_pkg' / 'msg' / 'Middle.msg').write_text('my_pkg/Leaf leaf\n')
    (tmp_path / 'my_pkg' / 'msg' / 'Outer.msg').write_text(
        'builtin_interfaces/Time stamp\nmy_pkg/Inner[2] pair\nmy_pkg/Middle[] chain\n'
    )
    types = MessageTypes([tmp_path])
    assert types.has_stamp('my_pkg/msg/Outer')
    definition = types.definition('my_pkg/msg/Outer')
    for dependency in ('Inner', 'Middle', 'Leaf'):  # an array, a sequence, a nested field
        assert f'MSG: my_pkg/{dependency}' in definition
    (tmp_path / 'my_pkg' / 'msg' / 'Broken.msg').write_text('my_pkg/Missing m\n')
    with pytest.raises(BagError, match='my_pkg/msg/Missing'):
        types.definition('my_pkg/msg/Broken')
