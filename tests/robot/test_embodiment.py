"""Embodiment configs: the bundled ones load with the expected dimensions; errors name the key."""

from __future__ import annotations

import numpy as np
import pytest
from robot_helpers import SHARED_DATA

from skelpipe.errors import BadConfig
from skelpipe.robot.actions import action_names
from skelpipe.robot.embodiment import bundled_names, load_embodiment
from skelpipe.robot.rig import RigModel


@pytest.fixture
def urdf_path(monkeypatch):
    if not (SHARED_DATA / "urdf").is_dir():
        pytest.skip("../shared/data is not present")
    monkeypatch.setenv("SKELPIPE_URDF_PATH", str(SHARED_DATA / "urdf"))


@pytest.mark.parametrize("name,state,action,quality", [
    ("fr3_xhand", 2 * (7 + 12), 42, (16, 5, 0)),
    ("fr3_inspire", 2 * (7 + 6), 38, (17, 4, 0)),
    ("fr3_allegro", 2 * (7 + 16), 2 * (9 + 16), (17, 0, 4)),
    ("fr3_shadow", 2 * (7 + 24), 2 * (9 + 24), (21, 0, 0)),
])
def test_bundled_configs(urdf_path, name, state, action, quality):
    assert name in bundled_names()
    emb = load_embodiment(name)
    rig = RigModel(emb)
    assert len(emb.state_names()) == state
    assert len(action_names(emb, rig.hand_joint_names)) == action
    q = emb.hands["left"].quality()
    assert (q.count("physical"), q.count("interpolated"), q.count("missing")) == quality
    pose = rig.forward(np.zeros((2, state)))
    missing = np.isnan(pose.keypoints_base[0, 1, :, 0])
    assert missing.sum() == quality[2]  # missing points stay NaN, never invented
    if name == "fr3_allegro":
        assert missing[17:].all()


def test_inspire_coupled_joints_are_expanded(urdf_path):
    emb = load_embodiment("fr3_inspire")
    rig = RigModel(emb)
    q = np.zeros((1, 26))
    q[0, 7 + 2] = 1.0  # left index_proximal_joint
    pose = rig.forward(q)
    names = rig.hand_joint_names["left"]
    q_all = pose.hand_joints_all["left"][0]
    # URDF mimic: index_intermediate = 1.06399 * index_proximal - 0.04545
    assert np.isclose(q_all[names.index("index_intermediate_joint")], 1.06399 - 0.04545)


def test_typo_and_structure_errors(tmp_path):
    base = (load_embodiment("fr3_xhand").path).read_text()
    cases = {
        "arms.right.flange_lnk": ("flange_link: fr3_link8\n    joint_names", "flange_lnk: fr3_link8\n    joint_names", 1),
        "camera.resize.mode": ("camera:\n", "camera:\n  resize: {width: 100, height: 100, mode: squash}\n", 1),
        "sync.clock": ("clock: auto", "clock: gps", 1),
        "hands.left.keypoints.wrist": ("      wrist: left_hand_link\n", "", 1),
    }
    for key, (old, new, count) in cases.items():
        p = tmp_path / f"{key}.yaml"
        text = base.replace(old, new, count)
        assert text != base
        p.write_text(text.replace("urdf/", str(load_embodiment("fr3_xhand").path.parent / "urdf") + "/"))
        with pytest.raises(BadConfig) as info:
            load_embodiment(p)
        assert key in info.value.one_line(), (key, info.value.one_line())


def test_missing_urdf_file_names_the_key(monkeypatch):
    monkeypatch.delenv("SKELPIPE_URDF_PATH", raising=False)
    with pytest.raises(BadConfig, match=r"hands\.left\.urdf: file not found"):
        load_embodiment("fr3_inspire")


def test_coupled_joint_listed_as_actuated_is_rejected(urdf_path):
    with pytest.raises(BadConfig, match=r"hands\.left\.joint_names\[2\].*coupled"):
        load_embodiment("fr3_inspire", {"hands.left.joint_names": [
            "thumb_proximal_yaw_joint", "thumb_proximal_pitch_joint", "index_intermediate_joint",
            "index_proximal_joint", "middle_proximal_joint", "ring_proximal_joint", "pinky_proximal_joint"]})


def test_config_schema_validates_bundled_configs_and_catches_typos(tmp_path):
    """``skelpipe config-schema embodiment`` prints a JSON Schema that accepts every bundled config
    (as an editor would check the YAML) and rejects a misspelt key."""
    import json

    import jsonschema
    import yaml
    from typer.testing import CliRunner

    from skelpipe.cli import app
    from skelpipe.robot.embodiment import BUNDLED_DIR

    result = CliRunner().invoke(app, ["config-schema", "embodiment"])
    assert result.exit_code == 0, result.output
    schema = json.loads(result.output)
    validator = jsonschema.Draft202012Validator(schema)
    for name in bundled_names():
        raw = yaml.safe_load((BUNDLED_DIR / f"{name}.yaml").read_text())
        assert not list(validator.iter_errors(raw)), name
    raw = yaml.safe_load((BUNDLED_DIR / "fr3_xhand.yaml").read_text())
    raw["arms"]["left"]["flange_lnk"] = raw["arms"]["left"].pop("flange_link")
    raw["hands"]["right"]["keypoints"]["wrist"] = 3
    errors = list(validator.iter_errors(raw))
    assert {tuple(e.absolute_path) for e in errors} == {("arms", "left"), ("hands", "right")}
    deep = {tuple(c.absolute_path) for e in errors for c in e.context}  # inside Optional's anyOf
    assert ("hands", "right", "keypoints", "wrist") in deep


def test_bad_embodiment_is_one_line_with_key_path_exit_2(tmp_path):
    """A real YAML with two mistakes: one line naming both key paths, exit 2, no traceback."""
    import yaml
    from typer.testing import CliRunner

    from skelpipe.cli import app
    from skelpipe.robot.embodiment import BUNDLED_DIR

    raw = yaml.safe_load((BUNDLED_DIR / "fr3_xhand.yaml").read_text())
    raw["sync"]["clock"] = "gps"
    raw["arms"]["left"]["jiont_names"] = raw["arms"]["left"].pop("joint_names")
    cfg = tmp_path / "rig.yaml"
    cfg.write_text(yaml.safe_dump(raw))
    result = CliRunner().invoke(app, ["ingest-robot", str(tmp_path / "none.mcap"), "-e", str(cfg), "-o", str(tmp_path / "o")])
    assert result.exit_code == 2
    lines = [l for l in result.output.splitlines() if l.strip()]
    assert len(lines) == 1 and "Traceback" not in result.output, result.output
    assert "rig.yaml" in lines[0] and "sync.clock" in lines[0] and "'auto', 'header' or 'log'" in lines[0]
    assert "arms.left.jiont_names: unknown key (did you mean 'joint_names'?)" in lines[0]
    assert "arms.left.joint_names: missing required key" in lines[0]
    assert not (tmp_path / "o").exists()


def test_overrides_do_not_leak_into_the_next_load(urdf_path):
    """The parsed YAML is cached per process; each load gets its own copy to override."""
    base = load_embodiment("fr3_xhand")
    changed = load_embodiment("fr3_xhand", {"sync.max_gap_periods": base.sync.max_gap_periods + 7})
    assert changed.sync.max_gap_periods == base.sync.max_gap_periods + 7
    assert load_embodiment("fr3_xhand").sync.max_gap_periods == base.sync.max_gap_periods
