"""Rewrite the wheel builder's include paths in the venv's installed CMake export files.

The ROS 2 Jazzy wheels on PyPI were built under /opt/python/cp311-cp311; their CMake exports
name that interpreter's include directory and numpy's, so rosidl_generate_interfaces fails at
CMake generate time ("includes non-existent path"). This rewrites both to the venv's own paths.
Idempotent: a second run finds nothing to change.

usage: python scripts/fix_cmake_paths.py VENV
"""

import pathlib
import sys
import sysconfig

import numpy

BUILDER_PYTHON_INCLUDE = '/opt/python/cp311-cp311/include/python3.11'
BUILDER_NUMPY_INCLUDE = '/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include'


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    share = pathlib.Path(argv[1]) / 'share'
    if not share.is_dir():
        print(f'fix_cmake_paths: {share} is not a directory', file=sys.stderr)
        return 1
    replacements = {
        BUILDER_NUMPY_INCLUDE: numpy.get_include(),
        BUILDER_PYTHON_INCLUDE: sysconfig.get_paths()['include'],
    }
    changed = 0
    for path in share.rglob('*.cmake'):
        text = path.read_text()
        new = text
        for old, value in replacements.items():
            new = new.replace(old, value)
        if new != text:
            path.write_text(new)
            changed += 1
    print(f'fix_cmake_paths: rewrote include paths in {changed} CMake files under {share}')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
