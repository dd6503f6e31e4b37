"""config/dds/fastdds.xml: the Fast DDS defaults every script's processes load (scripts/env.sh)."""

from __future__ import annotations

import os
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PROFILE = ROOT / 'config' / 'dds' / 'fastdds.xml'
NS = {'dds': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def test_the_default_writer_profile_asks_for_acknowledgements_every_100_ms() -> None:
    root = ET.parse(PROFILE).getroot()
    [writer] = root.findall('dds:profiles/dds:data_writer', NS)
    assert writer.get('is_default_profile') == 'true'
    period = writer.find('dds:times/dds:heartbeatPeriod', NS)
    assert period is not None
    seconds = (
        int(period.findtext('dds:sec', '', NS))
        + int(period.findtext('dds:nanosec', '', NS)) * 1e-9
    )
    assert seconds == 0.1


def test_env_sh_points_fast_dds_at_the_profile_unless_the_caller_chose_one() -> None:
    def loaded(**env: str) -> str:
        base = {k: v for k, v in os.environ.items() if k != 'FASTRTPS_DEFAULT_PROFILES_FILE'}
        return subprocess.run(
            ['bash', '-c', 'source scripts/env.sh && echo "$FASTRTPS_DEFAULT_PROFILES_FILE"'],
            cwd=ROOT, env={**base, **env}, capture_output=True, text=True, check=True,
        ).stdout.strip()  # fmt: skip

    assert Path(loaded()) == PROFILE
    assert loaded(FASTRTPS_DEFAULT_PROFILES_FILE='mine.xml') == 'mine.xml'
