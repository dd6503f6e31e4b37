"""The layers of the source tree and their import rule, derived from the tree itself.

* ROS lives only in ``formation_ctrl.ros`` and in modules named ``*_node``: every other module
  (the core, recording I/O, analysis, the launcher, the CLIs, the simulator's pure parts) must
  import without loading rclpy.
* Layers import downwards only: ``core`` imports nothing of the project but itself; ``ros``
  imports ``core``; ``recording`` imports ``core`` and ``ros``; ``analysis`` imports ``core``
  and ``recording``; ``launch`` imports ``core``; ``cli`` may import any of them.
* ``unicycle_sim`` depends on ``formation_ctrl``, never the reverse.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = {
    'formation_ctrl': ROOT / 'src' / 'formation_ctrl',
    'unicycle_sim': ROOT / 'src' / 'unicycle_sim',
}

#: Which layers of formation_ctrl each layer may import.
ALLOWED = {
    'core': {'core'},
    'ros': {'core', 'ros'},
    'recording': {'core', 'ros', 'recording'},
    'analysis': {'core', 'recording', 'analysis'},
    'launch': {'core', 'launch'},
    'cli': {'core', 'ros', 'recording', 'analysis', 'launch', 'cli'},
}


def _modules() -> dict[str, Path]:
    out = {}
    for top, base in PACKAGES.items():
        for path in sorted((base / top).rglob('*.py')):
            parts = list(path.relative_to(base).with_suffix('').parts)
            if parts[-1] == '__init__':
                parts = parts[:-1]
            out['.'.join(parts)] = path
    return out


MODULES = _modules()


def _is_ros(module: str) -> bool:
    return module.startswith('formation_ctrl.ros') or module.endswith('_node')


#: Modules that must import without rclpy (``__main__`` modules run a program on import).
PURE = sorted(m for m in MODULES if not _is_ros(m) and not m.endswith('__main__'))


def _imports(module: str, path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == '__init__.py' else module.rsplit('.', 1)[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')
                base = base[: len(base) - node.level + 1]
                name = '.'.join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ''
            found.add(name)
    return found


def test_the_tree_has_the_layers_the_rule_names() -> None:
    layers = {
        m.split('.')[1] for m in MODULES if m.startswith('formation_ctrl.') and m.count('.') >= 1
    }
    assert {'core', 'ros', 'recording', 'analysis', 'cli'} <= layers
    assert layers <= set(ALLOWED), f'a layer without an import rule: {layers - set(ALLOWED)}'


@pytest.mark.parametrize('module', sorted(MODULES))
def test_every_module_imports_only_the_layers_below_it(module: str) -> None:
    imported = _imports(module, MODULES[module])
    if module.startswith('formation_ctrl'):
        assert not any(n.split('.')[0] == 'unicycle_sim' for n in imported), (
            f'{module} imports unicycle_sim: the simulator depends on the core, never the reverse'
        )
    parts = module.split('.')
    if parts[0] != 'formation_ctrl' or len(parts) < 2:
        return
    layer = parts[1]
    used = {n.split('.')[1] for n in imported if n.startswith('formation_ctrl.') and n.count('.')}
    assert used <= ALLOWED[layer], f'{module} ({layer}) imports {sorted(used - ALLOWED[layer])}'


def test_importing_every_module_outside_the_ros_layer_never_loads_rclpy() -> None:
    assert len(PURE) > 20
    code = (
        'import importlib, sys\n'
        f'for name in {PURE!r}:\n'
        '    importlib.import_module(name)\n'
        '    assert "rclpy" not in sys.modules, f"importing {name} loaded rclpy"\n'
    )
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [*(str(p) for p in PACKAGES.values()), env.get('PYTHONPATH', '')]
    )
    done = subprocess.run(
        [sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr


#: Import names of Python libraries and the rosdep keys package.xml declares them by.
PYTHON_KEYS = {
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'sympy': 'python3-sympy',
    'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'mcap': 'python3-mcap-pip',
    'mcap_ros2': 'python3-mcap-ros2-support-pip',
    'rosbags': 'python3-rosbags-pip',
    'zstandard': 'python3-zstandard',
    'foxglove': 'python3-foxglove-sdk-pip',
    'websockets': 'python3-websockets',
}


def _ros_packages() -> set[str]:
    """Names of the ROS packages installed in the environment (ament index) and in src/."""
    names = {p.name for p in (ROOT / 'src').iterdir() if (p / 'package.xml').is_file()}
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        index = Path(prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages'
        if index.is_dir():
            names.update(p.name for p in index.iterdir())
    return names


@pytest.mark.parametrize('package', sorted(PACKAGES))
def test_every_package_xml_declares_what_its_code_imports(package: str) -> None:
    import xml.etree.ElementTree as ET

    manifest = ET.parse(PACKAGES[package] / 'package.xml').getroot()
    declared = {
        e.text or ''
        for tag in ('depend', 'exec_depend', 'build_depend')
        for e in manifest.iter(tag)
    }
    ros = _ros_packages()
    assert 'rclpy' in ros, 'no ament index found: run under scripts/env.sh'
    needed = set()
    for module, path in MODULES.items():
        if module.split('.')[0] != package:
            continue
        for name in _imports(module, path):
            top = name.split('.')[0]
            if top == package or not top:
                continue
            if top in ros:
                needed.add(top)
            elif top in PYTHON_KEYS:
                needed.add(PYTHON_KEYS[top])
    assert needed <= declared, f'{package}/package.xml lacks {sorted(needed - declared)}'
    project = {p for p in PACKAGES if p != package}
    assert not (declared & project) - needed, (
        f'{package}/package.xml declares project packages its code does not import: '
        f'{sorted((declared & project) - needed)}'
    )
