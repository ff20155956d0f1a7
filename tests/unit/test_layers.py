"""Dependencies point one way (docs/architecture.md, layers), and package.xml says so.

imftc_common (bottom) <- imftc_plant, imftc_observers, imftc_control, imftc_ev (middle, none of
which imports another) <- imftc_bringup (top). Every import of every module is read from its
syntax tree, including the lazy ones inside functions, so an upward import cannot hide in a
function body. Each package.xml's <depend>/<exec_depend> list must be exactly what the package
imports: the imftc and ROS packages, the python dependencies under their rosdep keys, and the
message packages of the contract's topics, which imftc_common imports by name at run time.
"""
from __future__ import annotations

import ast
import pathlib
import sys
import xml.etree.ElementTree as ET

import pytest

SRC = pathlib.Path(__file__).resolve().parents[2] / 'src'
BOTTOM = 'imftc_common'
MIDDLE = ('imftc_plant', 'imftc_observers', 'imftc_control', 'imftc_ev')
TOP = 'imftc_bringup'
PACKAGES = (BOTTOM, *MIDDLE, TOP)
ALLOWED = {BOTTOM: {BOTTOM}, TOP: set(PACKAGES), **{m: {BOTTOM, m} for m in MIDDLE}}
ROS = {'rclpy', 'std_msgs', 'sensor_msgs', 'geometry_msgs', 'rosgraph_msgs', 'lifecycle_msgs',
       'builtin_interfaces', 'ament_index_python'}
# python imports -> their rosdep keys (pip-only packages: the '-pip' key)
PYTHON = {'numpy': 'python3-numpy', 'yaml': 'python3-yaml', 'matplotlib': 'python3-matplotlib',
          'lz4': 'python3-lz4', 'zstandard': 'python3-zstandard', 'tqdm': 'python3-tqdm',
          'mcap': 'python3-mcap-pip', 'foxglove': 'python3-foxglove-sdk-pip',
          'websockets': 'python3-websockets', 'pyarrow': 'python3-pyarrow',
          'distributed': 'python3-distributed', 'dask': 'python3-dask', 'numba': 'python3-numba'}


def imports(path: pathlib.Path):
    """(line, top-level module) of every absolute import in the file, at any depth."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name.split('.')[0]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.lineno, node.module.split('.')[0]


def modules(pkg: str):
    return sorted((SRC / pkg / pkg).rglob('*.py'))


def package_imports(pkg: str) -> set:
    std = set(sys.stdlib_module_names) | {'__future__'}
    return {m for f in modules(pkg) for _, m in imports(f) if m not in std}


def test_the_walker_sees_lazy_imports(tmp_path):
    f = tmp_path / 'm.py'
    f.write_text('import os\n\ndef f():\n    from imftc_bringup.sim import simulate\n'
                 '    import numpy.linalg\n')
    assert [m for _, m in imports(f)] == ['os', 'imftc_bringup', 'numpy']


@pytest.mark.parametrize('pkg', PACKAGES)
def test_no_import_against_the_layers(pkg):
    assert modules(pkg), pkg
    bad = [f'{f.relative_to(SRC)}:{line}: imports {m}'
           for f in modules(pkg) for line, m in imports(f)
           if m.startswith('imftc_') and m not in ALLOWED[pkg]]
    assert not bad, '\n'.join(bad)


def _declared(pkg: str) -> set:
    root = ET.parse(SRC / pkg / 'package.xml').getroot()
    return {e.text.strip() for e in root if e.tag in ('depend', 'exec_depend')}


def _required(pkg: str) -> set:
    need = set()
    for m in package_imports(pkg) - {pkg}:
        if m.startswith('imftc_') or m in ROS:
            need.add(m)
        else:
            assert m in PYTHON, f'{pkg} imports {m}: add its rosdep key to PYTHON in this test'
            need.add(PYTHON[m])
    if pkg == BOTTOM:   # contract.msg_class imports the topics' message packages by name
        from imftc_common import contract as C
        need |= {t.type_name.split('/')[0] for t in (*C.ALL_TOPICS, C.HANDOVER)}
    return need


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_xml_depends_on_what_the_package_imports(pkg):
    declared, required = _declared(pkg), _required(pkg)
    assert declared == required, (f'{pkg}/package.xml: missing {sorted(required - declared)}, '
                                  f'not imported {sorted(declared - required)}')
