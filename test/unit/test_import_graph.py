"""No import circle among gpinet_ros's modules, lazy (function-level) imports included.

The graph is read from the source (ast, nothing imported): an edge A -> B for every
`import B`, `from B import x` or `from .B import x` anywhere in A, where `from P import x`
names the module P.x when that is a module of the package and P otherwise. A package's
__init__ reached only because a submodule's name passes through it is no edge.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / 'gpinet_ros'


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob('*.py'):
        parts = list(path.relative_to(ROOT).with_suffix('').parts)
        if parts[-1] == '__init__':
            parts = parts[:-1]
        out['.'.join(parts)] = path
    return out


def import_graph() -> dict[str, set[str]]:
    modules = _modules()
    graph = {}
    for name, path in modules.items():
        package = name.split('.') if path.name == '__init__.py' else name.split('.')[:-1]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = package[:len(package) - node.level + 1] if node.level else []
                prefix = '.'.join(base + ([node.module] if node.module else []))
                for a in node.names:
                    full = f'{prefix}.{a.name}'
                    targets.add(full if full in modules else prefix)
        graph[name] = {t for t in targets if t in modules and t != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_sees_lazy_and_relative_imports():
    graph = import_graph()
    assert 'gpinet_ros.core.verification' in graph['gpinet_ros.core.pipeline']
    # a function-level import (odometry imports the verification inside _verify)
    assert 'gpinet_ros.core.verification' in graph['gpinet_ros.core.odometry']
    assert cycles({'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}) == [['a', 'b', 'c']]


def test_no_import_circle_in_the_package():
    found = cycles(import_graph())
    assert not found, f'modules that import each other (directly or round about): {found}'


def test_core_imports_neither_ros_nor_the_tools():
    for name, targets in import_graph().items():
        if name.startswith('gpinet_ros.core'):
            bad = [t for t in targets if t.startswith(('gpinet_ros.ros', 'gpinet_ros.learning',
                                                       'gpinet_ros.evaluation'))]
            assert not bad, (name, bad)


def test_verdicts_are_formed_in_decision_only():
    """The verdict texts (and so the rules that choose them) have one home: core/decision.py;
    the pipeline, odometry and the calibration tools call decide."""
    phrases = ('ok (confidence', 'ambiguous: a distinct pose', 'not reproduced: none of')
    for phrase in phrases:
        homes = {p.relative_to(ROOT).as_posix()
                 for folder in ('gpinet_ros', 'benchmarks') for p in (ROOT / folder).rglob('*.py')
                 if phrase in p.read_text()}
        assert homes == {'gpinet_ros/core/decision.py'}, (phrase, homes)
