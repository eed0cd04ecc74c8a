"""The numpy FK of the conversion path (skelpipe.robot.fk) on every bundled and shared URDF:
the same joint columns as pytorch-kinematics and its link poses (which it builds from float32
origins: agreement to 1e-6), yourdfpy's float64 link poses to 1e-12; and the conversion path never
imports torch."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from robot_helpers import SHARED_DATA

from skelpipe.robot.kinematics import KinematicChain, quiet_parser
from skelpipe.robot.urdf import urdf_facts

BUNDLED = Path(__file__).resolve().parents[2] / "skelpipe" / "embodiments" / "urdf"
URDFS = sorted(BUNDLED.glob("*.urdf")) + sorted((SHARED_DATA / "urdf").glob("*/*.urdf"))


@pytest.mark.parametrize("urdf", URDFS, ids=lambda p: p.name)
def test_numpy_fk_matches_pytorch_kinematics(urdf):
    import pytorch_kinematics as pk
    import torch

    quiet_parser()
    facts = urdf_facts(urdf)
    ref = pk.build_chain_from_urdf(facts.xml).to(dtype=torch.float64)
    links = sorted(facts.links)
    chain = KinematicChain(urdf, links)
    assert chain.joint_names == list(ref.get_joint_parameter_names())        # interchangeable q columns
    q = np.random.default_rng(0).uniform(-1.5, 1.5, (16, len(chain.joint_names)))
    got = chain.forward(q)
    with torch.no_grad():
        want = ref.forward_kinematics(torch.from_numpy(q))
    for link in links:
        assert np.abs(got[link] - want[link].get_matrix().numpy()).max() < 1e-6, link    # metres / unit


@pytest.mark.parametrize("urdf", URDFS, ids=lambda p: p.name)
def test_numpy_fk_matches_yourdfpy_in_float64(urdf):
    import yourdfpy

    ref = yourdfpy.URDF.load(str(urdf), load_meshes=False, build_scene_graph=True)   # not the shared cached one
    links = sorted(urdf_facts(urdf).links)
    chain = KinematicChain(urdf, links)
    q = np.random.default_rng(2).uniform(-1.5, 1.5, (3, len(chain.joint_names)))
    got = chain.forward(q)
    for n in chain.joint_names:                    # the chain takes mimic joints as columns too
        ref.joint_map[n].mimic = None
    for b in range(len(q)):
        ref.update_cfg({n: q[b, i] for i, n in enumerate(chain.joint_names)})
        for link in links:
            want = ref.get_transform(link, ref.base_link)
            assert np.abs(got[link][b] - want).max() < 1e-12, link


def test_rerooted_chain_is_relative_to_its_root():
    urdf = BUNDLED / "fr3.urdf"
    full = KinematicChain(urdf, ["fr3_link7", "fr3_link3"])
    sub = KinematicChain(urdf, ["fr3_link7"], root_link="fr3_link3")
    q = np.random.default_rng(1).uniform(-1, 1, (5, len(full.joint_names)))
    a, b = full.forward(q), sub.forward(q)
    assert np.allclose(np.linalg.inv(a["fr3_link3"]) @ a["fr3_link7"], b["fr3_link7"], atol=1e-12)


def test_chains_are_built_once_per_process():
    urdf = BUNDLED / "fr3.urdf"
    assert KinematicChain.cached(urdf, ("fr3_link7",)) is KinematicChain.cached(urdf, ("fr3_link7",))


def test_ingest_path_does_not_import_torch_or_pyplot():
    code = ("import sys, skelpipe.stages.ingest_robot, skelpipe.robot.convert; "
            "print(sorted(m for m in ('torch', 'pytorch_kinematics', 'matplotlib.pyplot') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
