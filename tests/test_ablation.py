"""The ablation's plan and table: each study's command pins the settings it does not vary, and the
table's means and intervals are the hand-computed ones of the studies' rows; missing studies are
named, never silently left out."""

from __future__ import annotations

import json
import math
from pathlib import Path

import polars as pl
import pytest

from aa_viz.control.agent_evaluation import EVAL_COLUMNS
from aa_viz.control.safety_layer import RULE as LAYER_RULE
from aa_viz.errors import InputError
from aa_viz.studies.ablation import (
    BASE,
    CHOSEN,
    COMBINATIONS,
    FACTORS,
    LIMITED,
    LIMITED_FORMAT,
    ONE_BOUND,
    STUDIES,
    VARIANTS,
    ablation_tables,
    markdown,
    merge_records,
    study_arguments,
    study_name,
    study_record,
    study_targets,
)
from aa_viz.studies.runner import CELL_STATE
from aa_viz.studies.tables import STUDY

ROOT = Path(__file__).resolve().parents[1]


def test_every_study_pins_the_base_and_changes_one_setting():
    base = dict(BASE)
    for factor in FACTORS:
        args = study_arguments(Path("runs/demo"), "quick3x", factor)
        pairs = [a[2:].split("=", 1) for a in args if "=" in a]
        given = {key.replace("-", "_"): value for key, value in pairs}
        assert {"--quiet", "--resume"} <= set(args)
        assert given["episodes"] == "1800" and given["seeds"] == str(factor.seeds)
        assert factor.seeds >= 3  # the 3 seeds a factor; a once chosen one kept its 5
        assert given["ego_drl_styles"] == "" and given["name"] == study_name("quick3x", factor)
        changed = {k for k in base if given[k] != base[k]}
        assert changed == {k for k, _ in factor.options}
        assert len(changed) == (0 if factor.name == "base" else 1)
    for combination in COMBINATIONS:
        assert combination.seeds == 5 and len(combination.options) > 1
        assert combination.name not in {f.name for f in FACTORS}
    one_bound = dict(BASE) | dict(ONE_BOUND.options)
    for variant in VARIANTS:
        settings = dict(BASE) | dict(variant.options)
        assert variant.seeds == 3
        assert {k for k in settings if settings[k] != one_bound[k]} == {"residual_bound"}
    assert len({f.name for f in STUDIES}) == len(STUDIES)
    assert CHOSEN in STUDIES and CHOSEN.seeds == 5


def test_the_study_options_exist_and_parse():
    from aa_viz.cli import build_parser

    for factor in STUDIES:
        parsed = build_parser().parse_args(study_arguments(Path("r"), "quick", factor))
        assert parsed.run == Path("r") or str(parsed.run) == "r"


def study_configs(factor, style: str):
    """The configs the study of `factor` trains its C-DRL cell of `style` with."""
    from aa_viz.cli import build_parser
    from aa_viz.commands.agents import agent_configs_from_args
    from aa_viz.studies.grid import Cell

    args = build_parser().parse_args(study_arguments(Path("r"), "quick", factor))
    return Cell(style, "cdrl", 0).configs(agent_configs_from_args(args))


def test_the_chosen_studys_agents_are_the_one_bound_studies_in_their_bound():
    # so the one-bound rows hold the chosen agents in aggressive and normal, the +-4 row in
    # conservative
    for style in ("aggressive", "normal"):
        assert study_configs(CHOSEN, style) == study_configs(ONE_BOUND, style)
    wide = next(v for v in VARIANTS if dict(v.options)["residual_bound"] == "4")
    assert study_configs(CHOSEN, "conservative") == study_configs(wide, "conservative")
    assert study_configs(CHOSEN, "conservative") != study_configs(ONE_BOUND, "conservative")


def write_study(
    run: Path,
    name: str,
    rmse: dict[tuple[str, int], list[float | None]],
    layer_rule: int | None = None,
) -> None:
    """A study.parquet with C-DRL rows: (style, seed) -> after-recovery RMSE per test trace (None:
    the trace never reaches omega), final lambda 0.1 * seed, one avoidable violation on seed 2's
    first trace; and each cell's cell.json, trained with the safety layer's `layer_rule` (None:
    without the layer; 1: before the rule was written)."""
    rows = []
    for (style, seed), values in rmse.items():
        for i, value in enumerate(values):
            rows.append(
                {
                    "cell": f"{style}-cdrl-seed{seed}",
                    "settings": "base",
                    "controller": "cdrl",
                    "style": style,
                    "seed": seed,
                    "trace_id": f"t{i}",
                    "rmse_to_regressor_after": value,
                    "n_steps_after_recovery": 0 if value is None else 10,
                    "avoidable_violations": int(seed == 2 and i == 0),
                    "final_lambda": 0.1 * seed,
                    "seconds": 1.0,
                    "node_id": "",
                }
            )
    table = pl.DataFrame(rows).with_columns(
        pl.lit(None, dtype).alias(c) for c, dtype in EVAL_COLUMNS.items() if c not in rows[0]
    )
    path = run / "studies" / name / STUDY
    path.parent.mkdir(parents=True)
    table.write_parquet(path)
    for style, seed in rmse:
        state = {"configs": {"env": {"safety_layer": layer_rule is not None}}}
        if layer_rule not in (None, 1):
            state["safety_layer_rule"] = layer_rule
        cell = path.parent / f"{style}-cdrl-seed{seed}"
        cell.mkdir()
        (cell / CELL_STATE).write_text(json.dumps(state))


def test_the_table_gives_mean_and_interval_over_seeds(tmp_path):
    base, step = FACTORS[0], FACTORS[1]
    write_study(
        tmp_path,
        study_name("quick", base),
        {("normal", 0): [0.1, 0.3], ("normal", 1): [0.2, 0.2], ("normal", 2): [0.4, 0.6]},
    )
    write_study(tmp_path, study_name("quick", step), {("normal", 0): [0.5], ("normal", 1): [None]})
    write_study(
        tmp_path,
        study_name("quick3x", CHOSEN),
        {("normal", 0): [0.04], ("normal", 1): [0.04, None]},
        layer_rule=LAYER_RULE,
    )
    records = tmp_path / "records"
    records.mkdir()
    for length, factor in (
        ("quick", base),
        ("quick", step),
        ("quick", FACTORS[2]),
        ("quick3x", CHOSEN),
    ):
        record = study_record(tmp_path, length, factor)
        if record is None:  # FACTORS[2] was not run
            continue
        if factor is step:  # as recorded before the unrecovered traces were counted
            for row in record["per_seed"]:
                del row["unrecovered_traces"]
        (records / f"{record['study']}.json").write_text(json.dumps(record))
    assert study_record(tmp_path, "quick", FACTORS[2]) is None
    arguments = study_record(tmp_path, "quick", step)["arguments"]
    assert {"--seeds=2", "--styles=normal"} <= set(arguments)
    demo = {
        "controllers": [
            {
                "controller": "shielded_dnn",
                "style": "normal",
                "rmse_to_regressor_after": 0.15,
                "avoidable_violations": 0.0,
                "rms_jerk": 1.5,
            },
            {
                "controller": "dnn",
                "style": "normal",
                "rmse_to_regressor_after": 9.0,
                "avoidable_violations": 5.0,
                "rms_jerk": 0.2,
            },
        ]
    }
    doc = ablation_tables(records, demo)
    rows = {(r["factor"], r["style"]): r for r in doc["summary"]}
    normal = rows[("base", "normal")]
    # seed means 0.2, 0.2, 0.5: mean 0.3, sd 0.17321, t(0.975, 2) = 4.3027
    assert normal["seeds"] == 3
    assert normal["rmse_to_regressor_after"] == pytest.approx(0.3)
    assert normal["rmse_to_regressor_after_ci"] == pytest.approx(4.302653 * 0.173205 / 3**0.5, 1e-4)
    assert normal["avoidable_violations"] == pytest.approx(1 / 3)
    assert normal["final_lambda"] == pytest.approx(0.1)
    older = rows[("violation_measure-step", "normal")]
    # seed 1 never reached omega: no RMSE, so the mean is seed 0's alone; its one trace counts as
    # unrecovered even in a record without the count (a lower bound there)
    assert (older["seeds"], older["seeds_with_rmse"], older["unrecovered_traces"]) == (2, 1, 0.5)
    assert older["rmse_to_regressor_after"] == pytest.approx(0.5)
    assert older["rmse_to_regressor_after_ci"] is None
    assert doc["unrecovered_uncounted"] == [study_name("quick", step)]
    assert doc["shield"] == [
        {
            "style": "normal",
            "shield_rmse_after": pytest.approx(0.15),
            "shield_avoidable_violations": 0.0,
            "shield_rms_jerk": 1.5,
        }
    ]
    assert study_name("quick", FACTORS[2]) in doc["missing"]
    assert study_name("quick", base) not in doc["missing"]
    assert len(doc["per_seed"]) == 7
    # the chosen study ran at 3x, not at quick length: targets at 3x, none at quick length
    assert doc["targets"]["quick"] == []
    longer = {t["target"]: t for t in doc["targets"]["quick3x"] if t["style"] == "normal"}
    assert longer["RMSE after recovery <= shielded DNN's"]["met"]  # 0.04 <= 0.15
    assert longer["RMSE after recovery <= shielded DNN's"]["ours"] == pytest.approx(0.04)
    recovers = longer["reaches 1 s headway on every trace in every seed"]
    assert (recovers["ours"], recovers["met"]) == (1.0, False)  # seed 1's second trace
    text = markdown(doc)
    assert "| | shielded DNN (the bar) | – | 0.150 · 0 · jerk 1.50 | – |" in text
    assert "0.300 ± 0.430 (n=3) · 0.3 · λ 0.10 · jerk " in text
    assert "0.500 ± – (n=1 of 2) · 0.0 · λ 0.05 · jerk – · ≥ 0.5 unrecovered" in text
    assert "0.040 ± 0.000 (n=2) · 0.0 · λ 0.05 · jerk – · 0.5 unrecovered" in text
    assert f"`{study_name('quick', FACTORS[2])}`" in text
    json.dumps(doc, allow_nan=False)  # what the script writes


def test_a_study_trained_a_style_at_a_time_keeps_one_record(tmp_path):
    base = FACTORS[0]
    name = study_name("quick3x", base)
    trained = {("normal", 0): [0.2], ("normal", 1): [0.4], ("conservative", 0): [0.5]}
    write_study(tmp_path, name, trained | {("conservative", 1): [0.5]})
    earlier = study_record(tmp_path, "quick3x", base)
    for row in earlier["per_seed"]:  # recorded before the unrecovered traces were counted
        del row["unrecovered_traces"]
    earlier["arguments"].remove("--unsafe-ties=first")  # an option added since
    later = tmp_path / "later"
    write_study(
        later, name, {(s, seed): [0.1] for s in ("aggressive", "conservative") for seed in (0, 1)}
    )
    merged = merge_records(earlier, study_record(later, "quick3x", base), base)
    cells = [(r["style"], r["seed"], r["rmse_to_regressor_after"]) for r in merged["per_seed"]]
    # aggressive and conservative are the later study's, normal the earlier one's
    assert cells == [
        ("aggressive", 0, 0.1),
        ("aggressive", 1, 0.1),
        ("conservative", 0, 0.1),
        ("conservative", 1, 0.1),
        ("normal", 0, 0.2),
        ("normal", 1, 0.4),
    ]
    assert merged["arguments"] == study_arguments(Path("RUN"), "quick3x", base, 2)
    records = tmp_path / "records"
    records.mkdir()
    (records / f"{name}.json").write_text(json.dumps(merged))
    doc = ablation_tables(records, {"controllers": []})
    normal = next(r for r in doc["summary"] if r["style"] == "normal")
    assert normal["rmse_to_regressor_after"] == pytest.approx(0.3)
    assert (normal["unrecovered_traces"], doc["unrecovered_uncounted"]) == (0.0, [name])
    earlier["arguments"][earlier["arguments"].index("--cost-margin=0.05")] = "--cost-margin=0"
    with pytest.raises(InputError, match="--cost-margin=0"):
        merge_records(earlier, study_record(later, "quick3x", base), base)


def test_studies_trained_with_an_earlier_safety_layer_are_named(tmp_path):
    layered = next(f for f in COMBINATIONS if f.name == "shielded-residual-safety-layer")
    write_study(tmp_path, study_name("quick", layered), {("normal", 0): [0.2]}, LAYER_RULE)
    write_study(tmp_path, study_name("quick", FACTORS[0]), {("normal", 0): [0.2]})
    before = tmp_path / "before"  # cells trained before they wrote the rule
    write_study(before, study_name("quick", layered), {("normal", 0): [0.2]}, 1)
    now = study_record(tmp_path, "quick", layered)
    assert now["safety_layer_rule"] == LAYER_RULE
    assert "safety_layer_rule" not in study_record(tmp_path, "quick", FACTORS[0])  # no layer
    assert study_record(before, "quick", layered)["safety_layer_rule"] == 1
    earlier = {k: v for k, v in now.items() if k != "safety_layer_rule"}  # recorded before
    records = tmp_path / "records"
    records.mkdir()
    for record in (earlier, study_record(tmp_path, "quick", FACTORS[0])):
        (records / f"{record['study']}.json").write_text(json.dumps(record))
    doc = ablation_tables(records, {"controllers": []})
    assert doc["earlier_layer"] == [study_name("quick", layered)]
    assert "first rule (it looked 2 s ahead" in markdown(doc)
    with pytest.raises(InputError, match="safety layer rule 1"):
        merge_records(earlier | {"per_seed": [{"style": "aggressive"}]}, now, layered)
    assert merge_records(earlier, now, layered) == now  # every style trained anew
    (records / f"{now['study']}.json").write_text(json.dumps(now))
    assert ablation_tables(records, {"controllers": []})["earlier_layer"] == []


def test_the_committed_ablation_markdown_is_rendered_from_its_json():
    path = ROOT / "docs" / "results" / "ablation.json"
    doc = json.loads(path.read_text())
    assert (ROOT / "docs" / "results" / "ablation.md").read_text() == markdown(doc)
    assert all(not math.isnan(r["rmse_to_regressor_after"]) for r in doc["summary"])


def test_the_committed_ablation_json_is_rendered_from_the_committed_records():
    results = ROOT / "docs" / "results"
    demo = json.loads((results / "demo.json").read_text())
    rendered = json.loads(json.dumps(ablation_tables(results / "ablation", demo)))
    assert rendered == json.loads((results / "ablation.json").read_text())
    for path in sorted((results / "ablation").glob("*.json")):
        record = json.loads(path.read_text())
        if path.name == LIMITED:  # the DNN and the shield within the agents' limit
            assert record["format"] == LIMITED_FORMAT and record["rows"], path
            assert record["rows"] == rendered["within_limit"]
            continue
        assert path.stem == record["study"] and record["per_seed"], path


def test_the_chosen_study_trains_five_seeds_of_the_quick_profile():
    from aa_viz.config import AGENT_PROFILES

    args = study_arguments(Path("r"), "quick", CHOSEN)
    given = dict(a[2:].split("=", 1) for a in args if "=" in a)
    assert given["seeds"] == "5"
    # BASE with the chosen changes is the quick profile now, setting by setting
    profile = AGENT_PROFILES["quick"]
    for key, value in (dict(BASE) | dict(CHOSEN.options)).items():
        now = next(getattr(c, key) for c in profile if hasattr(c, key))
        if isinstance(now, bool):
            assert str(now).lower() == value, key
        elif isinstance(now, float | int):
            assert now == float(value), key
        elif isinstance(now, tuple):
            assert now == tuple(float(v) for v in value.split(",")), key
        else:
            assert now == value, key


def test_the_targets_read_the_chosen_study_against_the_shield():
    summary = [
        {
            "length": "quick",
            "factor": "chosen",
            "controller": "cdrl",
            "style": style,
            "rmse_to_regressor_after": rmse,
            "avoidable_violations_worst_seed": worst,
            "unrecovered_traces_worst_seed": never,
            "final_lambda": lam,
            "lagrange": 0.5,
        }
        for style, rmse, worst, never, lam in (
            ("aggressive", 0.2, 0, 0, 0.3),
            ("normal", 0.2, 1, 0, 0.01),
            ("conservative", 0.05, 0, 2, 0.2),
        )
    ]
    shield = [
        {"style": "aggressive", "shield_rmse_after": 0.25},
        {"style": "normal", "shield_rmse_after": 0.1},
        {"style": "conservative", "shield_rmse_after": 0.0},
    ]
    doc = {"summary": summary, "shield": shield}
    met = {(t["style"], t["target"]): t["met"] for t in study_targets(doc, "quick", "chosen")}
    recovers = "reaches 1 s headway on every trace in every seed"
    assert met == {
        ("aggressive", "no avoidable violation in any seed"): True,
        ("aggressive", recovers): True,
        ("aggressive", "RMSE after recovery <= shielded DNN's"): True,
        ("aggressive", "final lambda > 0.1"): True,
        ("normal", "no avoidable violation in any seed"): False,
        ("normal", recovers): True,
        ("normal", "RMSE after recovery <= shielded DNN's"): False,
        ("normal", "final lambda < 0.05"): True,
        ("conservative", "no avoidable violation in any seed"): True,
        ("conservative", recovers): False,  # two traces never reach 1 s in its worst seed
        ("conservative", "RMSE after recovery <= shielded DNN's"): False,
        ("conservative", "final lambda < 0.05"): False,
    }
    assert study_targets(doc, "quick3x", "chosen") == []
    # a study recorded before the count was kept: recovery is not judged, the rest is
    older = doc | {"unrecovered_uncounted": ["ablation-quick-chosen"]}
    judged = {(t["style"], t["target"]): t["met"] for t in study_targets(older, "quick", "chosen")}
    assert {k: v for k, v in judged.items() if k[1] == recovers} == {
        (style, recovers): None for style in ("aggressive", "normal", "conservative")
    }
    assert {k: v for k, v in judged.items() if k[1] != recovers} == {
        k: v for k, v in met.items() if k[1] != recovers
    }
