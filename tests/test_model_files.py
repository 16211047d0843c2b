"""Crafted model files (issue 13, items 5 and 6): regressor JSON, agent best.json and calibration
JSON validated against the dataclass fields with typed errors, sizes capped and shapes checked
against the safetensors header before anything is allocated; checkpoints whose two halves carry
one id and are refused when they disagree."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from safetensors.torch import save_file

from aa_viz.config import MAX_LAYER_WIDTH, EnvConfig, RegressorConfig, SACConfig
from aa_viz.control import checkpoint
from aa_viz.control.agent_files import actor_shapes, load_best_state
from aa_viz.control.checkpoint import load_state, save_state
from aa_viz.control.env import OBS_NAMES
from aa_viz.control.networks import Actor
from aa_viz.control.sac import SACLagrangian
from aa_viz.errors import ModelFileError
from aa_viz.predictors.calibrate import Calibration, load_calibration, save_calibration
from aa_viz.predictors.gipps import GippsParams
from aa_viz.predictors.idm import IDMParams
from aa_viz.predictors.model_files import config_from_json
from aa_viz.predictors.regressor import Regressor, state_shapes

ROOT = Path(__file__).resolve().parents[1]
SMALL_SAC = SACConfig(actor_hidden=(16, 32, 16), critic_hidden=(16, 16), batch_size=32)


def small_regressor(hidden: tuple[int, ...] = (32, 32, 16)) -> Regressor:
    cfg = RegressorConfig(hidden=hidden, dropout=(0.0,) * len(hidden))
    return Regressor(cfg, torch.zeros(8), torch.ones(8), {"style": "normal"})


def edit_json(path: Path, change) -> None:
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


@pytest.fixture
def no_linear(monkeypatch):
    """Fail the test if any torch.nn.Linear is constructed (nothing may be allocated)."""

    def refuse(*args, **kwargs):
        raise AssertionError(f"nn.Linear{args} built before the file was validated")

    monkeypatch.setattr(torch.nn, "Linear", refuse)


# --- the DNN regressor -------------------------------------------------------------------
@pytest.fixture
def regressor_file(tmp_path) -> Path:
    small_regressor().save(tmp_path / "dnn_normal")
    return tmp_path / "dnn_normal.json"


def test_a_saved_regressor_loads_after_validation(regressor_file):
    model = Regressor.load(regressor_file)
    assert model.cfg.hidden == (32, 32, 16) and model.meta == {"style": "normal"}


def test_huge_hidden_layers_are_refused_before_allocation(regressor_file, no_linear):
    edit_json(regressor_file, lambda d: d["config"].update(hidden=[20000, 20000, 8]))
    assert regressor_file.stat().st_size < 2048  # a 1 KB file asking for 1.6 GB
    with pytest.raises(ModelFileError) as info:
        Regressor.load(regressor_file)
    text = str(info.value)
    assert "dnn_normal.json: config: field 'hidden'" in text and str(MAX_LAYER_WIDTH) in text


def test_json_shapes_that_disagree_with_the_tensors_are_refused_before_allocation(
    regressor_file, no_linear
):
    edit_json(regressor_file, lambda d: d["config"].update(hidden=[64, 64, 64]))
    with pytest.raises(ModelFileError, match=r"tensor 'net\.0\.weight' is F32 \[32, 8\]"):
        Regressor.load(regressor_file)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda d: d["config"].update(lr="1e-4"), "'lr'"),
        (lambda d: d["config"].update(colour="red"), "'colour'"),
        (lambda d: d["config"].update(dropout=[0.5]), "'dropout'"),
        (lambda d: d.update(extra=1), "'extra'"),
        (lambda d: d["scaler"].update(std=[0.0] * 8), "'scaler.std'"),
        (lambda d: d["scaler"].update(mean=["x"] * 8), "'scaler.mean'"),
        (lambda d: d.pop("config"), "'config'"),
    ],
)
def test_bad_regressor_fields_are_typed_errors_naming_the_field(
    regressor_file, no_linear, change, field
):
    edit_json(regressor_file, change)
    with pytest.raises(ModelFileError, match=field) as info:
        Regressor.load(regressor_file)
    assert "dnn_normal.json" in str(info.value) and "Fix:" in str(info.value)


@settings(max_examples=15, deadline=None)
@given(hidden=st.lists(st.integers(1, 40), min_size=1, max_size=4))
def test_state_shapes_match_the_module(hidden):
    model = small_regressor(tuple(hidden))
    assert state_shapes(model.cfg) == {k: tuple(v.shape) for k, v in model.state_dict().items()}


# --- agent best models -------------------------------------------------------------------
@pytest.fixture
def best(tmp_path) -> Path:
    agent = SACLagrangian(SMALL_SAC)
    path = tmp_path / "best"
    save_state(
        path,
        {
            "actor": agent.actor.state_dict(),
            "lambda": 0.3,
            "episode": 10,
            "eval": {"return": -1.5, "violations": float("nan")},
            "constrained": True,
            "sac": dataclasses.asdict(SMALL_SAC),
            "env": dataclasses.asdict(EnvConfig()),
        },
    )
    return path


def edit_best(path: Path, change) -> None:
    edit_json(path.with_suffix(".json"), lambda d: change(d["state"]))


def test_a_valid_best_model_loads_like_load_state(best):
    state = load_best_state(best)
    plain = load_state(best)
    assert state.keys() == plain.keys() and state["lambda"] == 0.3
    agent = SACLagrangian(config_from_json(SACConfig, state["sac"]), EnvConfig(**state["env"]))
    agent.actor.load_state_dict(state["actor"])  # what load_agent does next


def test_huge_actor_is_refused_before_allocation(best, no_linear):
    edit_best(best, lambda s: s["sac"].update(actor_hidden=[60000] * 3))
    with pytest.raises(ModelFileError) as info:
        load_best_state(best)
    assert "best.json: sac: field 'actor_hidden'" in str(info.value)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda s: s.update(lam=0.5), "'lam'"),
        (lambda s: s.update({"lambda": "0.5"}), "'lambda'"),
        (lambda s: s.update({"lambda": 1.5}), "'lambda'"),
        (lambda s: s.pop("constrained"), "'constrained'"),
        (lambda s: s.update(constrained="yes"), "'constrained'"),
        (lambda s: s.update(episode=-1), "'episode'"),
        (lambda s: s["sac"].update(initial_lambda="0.5"), "'initial_lambda'"),
        (lambda s: s["sac"].update(gamma=1.0), "'gamma'"),
        (lambda s: s["sac"].update(extra=1), "'extra'"),
        (lambda s: s["env"].update(dt=-1), "'dt'"),
        (lambda s: s["env"].update(a_min=4.0, a_max=-4.0), "'a_min'"),
        (lambda s: s["env"].update(a_min=-2.0), "'env.a_min'"),
        (lambda s: s["sac"].update(actor_hidden=[32, 32, 32]), r"tensor 's\.actor\.trunk\.0"),
        (lambda s: s["actor"].pop("head.bias"), "'actor'"),
    ],
)
def test_bad_best_fields_are_typed_errors_naming_the_field(best, no_linear, change, field):
    edit_best(best, change)
    with pytest.raises(ModelFileError, match=field) as info:
        load_best_state(best)
    assert "best" in str(info.value) and "\n" not in str(info.value)


@settings(max_examples=10, deadline=None)
@given(hidden=st.lists(st.integers(1, 40), min_size=1, max_size=4))
def test_actor_shapes_match_the_module(hidden):
    actor = Actor(len(OBS_NAMES), tuple(hidden), 4.0)
    assert actor_shapes(tuple(hidden)) == {k: tuple(v.shape) for k, v in actor.state_dict().items()}


def test_crafted_files_are_refused_under_a_tight_address_space_limit(
    regressor_file, best, tmp_path
):
    """In a subprocess whose address space allows 512 MB more than it has after the imports (so a
    1.6 GB tensor cannot be allocated), both crafted files give their typed error."""
    edit_json(regressor_file, lambda d: d["config"].update(hidden=[20000, 20000, 8]))
    edit_best(best, lambda s: s["sac"].update(actor_hidden=[60000] * 3))
    script = textwrap.dedent(
        f"""
        import resource, sys
        import torch
        from aa_viz.control.agent_files import load_best_state
        from aa_viz.errors import ModelFileError
        from aa_viz.predictors.regressor import Regressor

        size = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmSize"))
        limit = size * 1024 + (512 << 20)
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        try:
            torch.empty(20000, 20000)
            sys.exit("the limit does not bite")
        except (RuntimeError, MemoryError):
            pass
        for load, path in ((Regressor.load, {str(regressor_file)!r}),
                           (load_best_state, {str(best)!r})):
            try:
                load(__import__("pathlib").Path(path))
                sys.exit("loaded")
            except ModelFileError as err:
                print("refused:", err)
        """
    )
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(
        [sys.executable, "-c", script],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.count("refused:") == 2 and "'hidden'" in done.stdout
    assert "'actor_hidden'" in done.stdout


# --- checkpoints: two halves, one id ----------------------------------------------------
def state_at(episode: int) -> dict:
    torch.manual_seed(episode)
    return {"weights": torch.randn(4, 3), "loop": {"episodes": episode}}


def test_json_from_another_save_than_the_tensors_is_refused(tmp_path):
    save_state(tmp_path / "a" / "checkpoint", state_at(100))
    save_state(tmp_path / "b" / "checkpoint", state_at(200))
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    (mixed / "checkpoint.json").write_bytes((tmp_path / "a" / "checkpoint.json").read_bytes())
    (mixed / "checkpoint.safetensors").write_bytes(
        (tmp_path / "b" / "checkpoint.safetensors").read_bytes()
    )
    with pytest.raises(ModelFileError) as info:
        load_state(mixed / "checkpoint")
    text = str(info.value)
    assert "checkpoint.json" in text and "different save than checkpoint.safetensors" in text
    assert "resume from scratch" in text and "restore both" in text
    assert load_state(tmp_path / "b" / "checkpoint")["loop"]["episodes"] == 200


def test_a_kill_between_the_two_writes_is_refused_not_resumed(tmp_path, monkeypatch):
    path = tmp_path / "checkpoint"
    save_state(path, state_at(100))

    def killed(*args, **kwargs):
        raise KeyboardInterrupt  # the process dies after the tensors, before the JSON

    monkeypatch.setattr(checkpoint, "write_text_atomic", killed)
    with pytest.raises(KeyboardInterrupt):
        save_state(path, state_at(200))
    with pytest.raises(ModelFileError, match="different save"):
        load_state(path)


def test_tampered_tensor_bytes_are_refused(tmp_path):
    path = tmp_path / "checkpoint"
    save_state(path, state_at(1))
    data = bytearray(path.with_suffix(".safetensors").read_bytes())
    data[-1] ^= 0xFF
    path.with_suffix(".safetensors").write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match="different save"):
        load_state(path)


def test_checkpoints_from_before_the_id_still_load(tmp_path):
    path = tmp_path / "old"
    tensors: dict = {}
    tree = checkpoint._split(state_at(7), "s", tensors)
    save_file(tensors, str(path.with_suffix(".safetensors")))
    path.with_suffix(".json").write_text(json.dumps(tree))
    state = load_state(path)
    assert state["loop"] == {"episodes": 7} and torch.equal(
        state["weights"], state_at(7)["weights"]
    )


def test_the_json_records_the_tensor_hash(tmp_path):
    from data_adapters.io import file_sha256

    save_state(tmp_path / "ck", state_at(3))
    doc = json.loads((tmp_path / "ck.json").read_text())
    assert doc["tensors_sha256"] == file_sha256(tmp_path / "ck.safetensors")


# --- calibration files -------------------------------------------------------------------
@pytest.fixture
def calibration(tmp_path) -> Path:
    cal = Calibration("idm", IDMParams(), "open_loop", 0.4, 100, 1.0)
    return save_calibration(tmp_path / "idm_mae_normal.json", cal, "normal")


@pytest.mark.parametrize(
    ("name", "value"),
    [("v0", math.nan), ("T", -1.0), ("a", 0.0), ("b", "1.5"), ("s0", -0.1), ("delta", 0.0)],
)
def test_nan_negative_or_zero_parameters_are_refused(calibration, name, value):
    edit_json(calibration, lambda d: d["params"].update({name: value}))
    with pytest.raises(ModelFileError, match=f"field 'params.{name}'"):
        load_calibration(calibration)


def test_a_zero_minimum_gap_is_a_real_calibration(calibration):
    edit_json(calibration, lambda d: d["params"].update(s0=0.0))
    assert load_calibration(calibration).params.s0 == 0.0


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    kind=st.sampled_from(["idm", "gipps"]),
    data=st.data(),
    value=st.one_of(
        st.floats(allow_nan=True, allow_infinity=False),
        st.sampled_from([0.0, -0.0, -1.0, "x", True, None, [1.0]]),
    ),
)
def test_any_parameter_value_loads_finite_or_is_a_typed_error(tmp_path, kind, data, value):
    params = IDMParams() if kind == "idm" else GippsParams()
    name = data.draw(st.sampled_from([f.name for f in dataclasses.fields(params)]))
    path = save_calibration(
        tmp_path / "c.json", Calibration(kind, params, "closed_loop", 1.0, 3, 0.5)
    )
    edit_json(path, lambda d: d["params"].update({name: value}))
    try:
        loaded = load_calibration(path)
    except ModelFileError as err:
        assert name in str(err)
        return
    assert all(math.isfinite(v) and v >= 0 for v in dataclasses.asdict(loaded.params).values())
    assert getattr(loaded.params, name) > 0 or name == "s0"


def test_the_size_caps_count_the_real_networks():
    from aa_viz.config import ACTOR_INPUTS, REGRESSOR_INPUTS, mlp_parameters
    from aa_viz.driving.drive import FEATURES

    assert REGRESSOR_INPUTS == len(FEATURES) and ACTOR_INPUTS == len(OBS_NAMES)
    model = small_regressor((32, 16))
    assert mlp_parameters(REGRESSOR_INPUTS, (32, 16), 1) == sum(
        p.numel() for p in model.parameters()
    )
    actor = Actor(ACTOR_INPUTS, (16, 8), 4.0)
    assert mlp_parameters(ACTOR_INPUTS, (16, 8), 2) == sum(p.numel() for p in actor.parameters())
