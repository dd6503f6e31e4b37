"""docs/nodes.md is what scripts/nodes_doc.py makes of it: its topic, service and parameter
tables are generated from formation_ctrl.ros.interfaces and each node's PARAMETERS."""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

from formation_ctrl.ros import interfaces as ifc

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / 'docs' / 'nodes.md'


def _generator() -> ModuleType:
    spec = importlib.util.spec_from_file_location('nodes_doc', ROOT / 'scripts' / 'nodes_doc.py')
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


GEN = _generator()


def test_the_doc_equals_what_the_generator_makes_of_it():
    text = DOC.read_text(encoding='utf-8')
    assert GEN.render(text) == text, (
        'docs/nodes.md is out of date: run python scripts/nodes_doc.py'
    )


def test_the_doc_says_how_to_regenerate_it():
    assert f'source scripts/env.sh && {GEN.COMMAND}' in DOC.read_text(encoding='utf-8')


@pytest.mark.parametrize('topic', [*ifc.ROBOT_TOPICS, *ifc.STACK_TOPICS, *ifc.VIEWER_TOPICS])
def test_every_topic_is_listed_with_its_type_and_qos(topic):
    row = f'| `{GEN._topic_name(topic)}` | `{topic.type_name}` | {GEN._qos(topic.qos)} |'
    assert row in DOC.read_text(encoding='utf-8')


@pytest.mark.parametrize('service', [ifc.PERTURB, ifc.CHANGE_FORMATION])
def test_every_service_is_listed_with_its_server(service):
    row = f'| `/{service.name}` | `{service.type_name}` | {service.server} |'
    assert row in DOC.read_text(encoding='utf-8')


@pytest.mark.parametrize('node', GEN.NODES, ids=lambda n: n.name)
def test_every_parameter_of_every_node_has_a_row(node):
    text = DOC.read_text(encoding='utf-8')
    for param in importlib.import_module(node.module).PARAMETERS:
        assert f'| `{param.name}` |' in text, f'{node.name}: {param.name}'


def test_a_stale_table_is_rebuilt_and_an_unknown_or_missing_block_is_an_error():
    text = DOC.read_text(encoding='utf-8')
    stale = text.replace('| `lead_time` | `0.1` |', '| `lead_time` | `0.5` |')
    assert stale != text and GEN.render(stale) == text
    with pytest.raises(ValueError, match="unknown generated block 'node:nobody'"):
        GEN.render(text + '\n<!-- generated: node:nobody -->\n<!-- end generated -->\n')
    start = text.index('<!-- generated: node:replayer -->')
    end = text.index('<!-- end generated -->', start) + len('<!-- end generated -->')
    with pytest.raises(ValueError, match='no generated block for node:replayer'):
        GEN.render(text[:start] + text[end:])


def test_the_doc_describes_the_run_id_the_domain_check_and_the_services():
    text = DOC.read_text(encoding='utf-8')
    for heading in ('## Run id', '## Domain check', '**Formation changes at run time**'):
        assert heading in text
    assert '--allow-shared-domain' in text and '--run-id N' in text
    assert 'scripts/change_formation.sh CHANGE' in text and 'scripts/perturb.sh' in text
