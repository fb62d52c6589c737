"""The SMPL joint count has one definition, posegpt.body.skeleton.NUM_JOINTS, which the code
uses wherever it means the joint count (no literal 24 in code; docstrings may say 24)."""

import ast

from tests.conftest import ROOT

SRC = ROOT / "src" / "posegpt"
DEFINITION = SRC / "body" / "skeleton.py"


def _modules():
    for path in sorted(SRC.rglob("*.py")):
        yield path, ast.parse(path.read_text())


def test_num_joints_is_defined_once():
    defined = [
        path.relative_to(ROOT)
        for path, tree in _modules()
        for node in ast.walk(tree)
        if isinstance(node, ast.Assign)
        and any(isinstance(t, ast.Name) and t.id == "NUM_JOINTS" for t in node.targets)
    ]
    assert defined == [DEFINITION.relative_to(ROOT)]


def test_no_literal_joint_count_in_code():
    literals = [
        f"{path.relative_to(ROOT)}:{node.lineno}"
        for path, tree in _modules()
        if path != DEFINITION
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and type(node.value) is int and node.value == 24
    ]
    assert not literals, literals
