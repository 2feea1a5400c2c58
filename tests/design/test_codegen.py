"""Code generation is deterministic, and what is committed in generated/ is what it makes."""

from __future__ import annotations

import json

import pytest

from seadrone.design import codegen
from seadrone.design.ocp import ParameterLayout, load_config
from seadrone.generated import GENERATED_DIR

FILES = ("seadrone_mpc.c", "seadrone_mpc.h", "seadrone_sqp.c", "seadrone_sqp.h", "manifest.json")


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    """One fresh `make codegen` into a temporary directory (it takes seconds: made once)."""
    out = tmp_path_factory.mktemp("codegen")
    codegen.generate(out)
    return out


def test_committed_generated_files_are_byte_identical_to_a_fresh_codegen(fresh):
    for name in FILES:
        committed = (GENERATED_DIR / name).read_bytes()
        assert (fresh / name).read_bytes() == committed, (
            f"generated/{name} is out of date: run `make codegen`"
        )


def test_codegen_twice_gives_the_same_bytes(fresh, tmp_path):
    codegen.generate(tmp_path)
    for name in FILES:
        assert (tmp_path / name).read_bytes() == (fresh / name).read_bytes()


def test_manifest_describes_the_layout_the_ocp_uses():
    man = json.loads((GENERATED_DIR / "manifest.json").read_text())
    cfg = load_config()
    lay = ParameterLayout.of(cfg)
    assert man["dimensions"]["n_w"] == lay.n_w
    assert man["dimensions"]["n_p"] == lay.n_p
    assert man["parameters"] == {k: list(v) for k, v in lay.offsets().items()}
    assert man["horizon"]["steps"] == cfg.steps
    assert man["halfplanes"] == cfg.halfplanes
    assert man["variables"]["hazard_slacks"] == list(lay.variable_offsets()["hazard_slacks"])
    assert man["constraints"]["halfplanes"] == list(lay.constraint_offsets()["halfplanes"])
    src = (GENERATED_DIR / "seadrone_mpc.c").read_text()
    assert man["manifest_id"] in src
    # the iteration-count hook is on CasADi's problem (cold solves) and on the kept ones (warm)
    assert src.count("SetIntermediateCallback(") == 2
    assert "d->ipopt = seadrone_problem(d);" in src and "d->status = seadrone_solve(d);" in src
    for key in cfg.ipopt_warm:  # every warm option is spliced in
        assert f'"{key}"' in src
