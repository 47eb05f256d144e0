"""One declaration per node type: every node dataclass is built by a scene model that declares
its class, category, description and minimal example, and every evaluator in
``sdf.eval.REGISTRIES`` has a rule for it or names it as left to a fallback, with the reason."""

from __future__ import annotations

import numpy as np
import pytest

import sdf
from sdf import nodes as n
from sdf.eval import REGISTRIES
from sdf.eval.prune import assess
from sdf.scene import MODELS, NodeModel
from sdf.scene.build import _SIMPLE

DECLARED = ("node", "category", "description", "minimal")


def node_classes() -> list[type[n.Node]]:
    """The concrete node dataclasses: subclasses of Node defined in sdf.nodes that nothing extends
    (Lattice is a shared base; a class a test defines elsewhere is not one of them)."""
    found, stack = set(), [n.Node]
    while stack:
        cls = stack.pop()
        subclasses = [s for s in cls.__subclasses__() if s.__module__.startswith("sdf.nodes")]
        stack.extend(subclasses)
        if not subclasses and cls is not n.Node:
            found.add(cls)
    return sorted(found, key=lambda c: c.__name__)


NODE_CLASSES = node_classes()


def walk(node: n.Node):
    yield node
    for child in node.children_nodes():
        yield from walk(child)


def example_node(cls: type[n.Node]) -> n.Node:
    """A node of class ``cls``, from the minimal example of the model that builds it."""
    model = next((m for m in MODELS.values() if m.node is cls), None)
    if model is None:
        pytest.fail(f"no scene model builds node type {cls.__name__}, so there is no example of it")
    return next(node for node in walk(sdf.load(model.minimal)) if type(node) is cls)


def test_the_walk_finds_every_node_type():
    assert len(NODE_CLASSES) >= 27
    missing = [c.__name__ for c in NODE_CLASSES if c.__name__ not in n.__all__]
    assert not missing, f"node classes not exported by sdf.nodes.__all__: {missing}"


@pytest.mark.parametrize("evaluator", sorted(REGISTRIES))
@pytest.mark.parametrize("cls", NODE_CLASSES, ids=lambda c: c.__name__)
def test_every_evaluator_has_a_rule_or_a_named_fallback(evaluator, cls):
    registry = REGISTRIES[evaluator]
    has_rule, left = registry.has_rule(cls), cls in registry.leaves
    assert has_rule or left, (
        f"evaluator {evaluator!r} has no rule for node type {cls.__name__} and does not name it as "
        f"left to a fallback: register one, or add {cls.__name__} to REGISTRIES[{evaluator!r}].leaves "
        "in sdf/eval/__init__.py with the reason")
    assert not (has_rule and left), (
        f"evaluator {evaluator!r} has a rule for node type {cls.__name__} but REGISTRIES"
        f"[{evaluator!r}].leaves still names it as left to the fallback: drop it from there")


@pytest.mark.parametrize("evaluator", sorted(REGISTRIES))
def test_a_fallback_is_named_with_its_reason(evaluator):
    registry = REGISTRIES[evaluator]
    if registry.leaves:
        assert registry.fallback and registry.reason, (
            f"evaluator {evaluator!r} leaves {[c.__name__ for c in registry.leaves]} to a fallback "
            "without naming it and its reason")
    stray = [c.__name__ for c in registry.leaves if c not in NODE_CLASSES]
    assert not stray, f"evaluator {evaluator!r} names {stray} as fallbacks, which are no node types"


@pytest.mark.parametrize("cls", NODE_CLASSES, ids=lambda c: c.__name__)
def test_prune_registry_matches_what_assess_does(cls):
    """prune dispatches by isinstance, so its registry is a tuple: check it against assess."""
    node = example_node(cls)
    mask = assess(node, np.zeros((1, 3)), np.ones((1, 3)))[2]
    assert (mask is not None) == REGISTRIES["prune"].has_rule(cls), (
        f"prune.assess {'gives' if mask is not None else 'gives no'} child mask for node type "
        f"{cls.__name__}, but REGISTRIES['prune'] says the opposite")


@pytest.mark.parametrize("node_type", sorted(MODELS))
def test_every_model_declares_its_node_type(node_type):
    model = MODELS[node_type]
    assert issubclass(model, NodeModel)
    missing = [name for name in DECLARED if not hasattr(model, name)]
    assert not missing, f"model {model.__name__} ({node_type!r}) does not declare {missing}"
    for name in DECLARED:
        assert name not in model.model_fields, f"{model.__name__}.{name} must be a ClassVar, not a key"
    assert model.node in NODE_CLASSES, (
        f"model {model.__name__} ({node_type!r}) builds {model.node!r}, which is no concrete node class")
    assert isinstance(model.category, str) and model.category
    assert isinstance(model.description, str) and model.description
    built = [node for node in walk(sdf.load(model.minimal)) if type(node) is model.node]
    assert built, (f"the minimal example of {node_type!r} builds no {model.node.__name__} "
                   f"(it built {type(sdf.load(model.minimal)).__name__})")


def test_simple_builds_are_derived_from_the_models():
    assert all(_SIMPLE[kind] is MODELS[kind].node for kind in _SIMPLE)


def test_every_node_class_is_built_by_a_model():
    built = {model.node for model in MODELS.values()}
    orphans = [c.__name__ for c in NODE_CLASSES if c not in built]
    assert not orphans, f"node types no scene model builds (declare `node = ...` on one): {orphans}"
    twice = [c.__name__ for c in built if sum(m.node is c for m in MODELS.values()) > 1]
    assert not twice, f"node types built by more than one model: {twice}"
