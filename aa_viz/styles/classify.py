"""Driving styles (paper Sec. III-A, IV-B): the hierarchical rule-based classifier that tags every
action, the per-trace labels, the per-style statistics of Fig. 3, and the filters the app uses.

The tree reads only the paper's X(t) = {headway theta, rel_v nu, ego_a, lead_a}. Symbols:
d = lead_a - ego_a (the acceleration difference, the coming change of nu), nu' = nu + tau * d
(nu anticipated after the horizon tau), theta_A / theta_N the aggressive / normal target headways,
eps_v / eps_a the rel_v and acceleration dead bands (all StylesConfig fields).

Level 1, headway band (Sec. III-A): H1 theta <= theta_A (at the aggressive target, 1.0 s);
H2 theta_A < theta <= theta_N (between the aggressive and the normal target, 1.5 s); H3 theta >
theta_N (above the normal target, where the conservative target 1.8 s lies).
Level 2, relative velocity: closing nu < -eps_v; steady |nu| <= eps_v; opening nu > eps_v.
Level 3, acceleration difference: egoharder d < -eps_a (the ego gains on the leader); matched
|d| <= eps_a; leadharder d > eps_a (the leader pulls away or the ego brakes harder). Where d works
against the current nu (closing with d > eps_a, opening with d < -eps_a) it splits once more:
reversing when nu' has left the closing (opening) band after tau, easing when it has not.
Each leaf matches the headway the action leads to in the long term with the style targets
(Kesting et al. 2008) and tags the style(s) whose target it keeps or moves toward (A aggressive,
N normal, C conservative). Along each branch the leaves are ordered: more ego acceleration never
tags less aggressively (C < N+C < N < A+N < A).

| leaf | condition | headway leads to | tags |
|---|---|---|---|
| H1-closing-egoharder | theta <= theta_A, nu < -eps_v, d < -eps_a | falls fast below the aggressive target | A |
| H1-closing-matched | theta <= theta_A, nu < -eps_v, abs(d) <= eps_a | keeps falling below the aggressive target | A |
| H1-closing-easing | theta <= theta_A, nu < -eps_v, d > eps_a, nu' < -eps_v | falls more slowly: the ego brakes to lengthen it | A+N |
| H1-closing-reversing | theta <= theta_A, nu < -eps_v, d > eps_a, nu' >= -eps_v | stops falling: the ego brakes toward the normal target | N |
| H1-steady-egoharder | theta <= theta_A, abs(nu) <= eps_v, d < -eps_a | starts to fall below the aggressive target | A |
| H1-steady-matched | theta <= theta_A, abs(nu) <= eps_v, abs(d) <= eps_a | held at the aggressive target | A |
| H1-steady-leadharder | theta <= theta_A, abs(nu) <= eps_v, d > eps_a | starts to rise toward the normal target | N |
| H1-opening-reversing | theta <= theta_A, nu > eps_v, d < -eps_a, nu' <= eps_v | stops rising: kept at the aggressive target | A |
| H1-opening-easing | theta <= theta_A, nu > eps_v, d < -eps_a, nu' > eps_v | rises slowly: the ego accelerates to stay short | A |
| H1-opening-matched | theta <= theta_A, nu > eps_v, abs(d) <= eps_a | rises toward the normal target | N |
| H1-opening-leadharder | theta <= theta_A, nu > eps_v, d > eps_a | rises fast, toward normal and beyond | N+C |
| H2-closing-egoharder | theta_A < theta <= theta_N, nu < -eps_v, d < -eps_a | falls fast toward the aggressive target | A |
| H2-closing-matched | theta_A < theta <= theta_N, nu < -eps_v, abs(d) <= eps_a | falls toward the aggressive target | A+N |
| H2-closing-easing | theta_A < theta <= theta_N, nu < -eps_v, d > eps_a, nu' < -eps_v | falls slowly, settling near normal | N |
| H2-closing-reversing | theta_A < theta <= theta_N, nu < -eps_v, d > eps_a, nu' >= -eps_v | stops falling near the normal target | N |
| H2-steady-egoharder | theta_A < theta <= theta_N, abs(nu) <= eps_v, d < -eps_a | starts to fall, still near the normal target | N |
| H2-steady-matched | theta_A < theta <= theta_N, abs(nu) <= eps_v, abs(d) <= eps_a | held near the normal target | N |
| H2-steady-leadharder | theta_A < theta <= theta_N, abs(nu) <= eps_v, d > eps_a | starts to rise to the normal target | N |
| H2-opening-reversing | theta_A < theta <= theta_N, nu > eps_v, d < -eps_a, nu' <= eps_v | stops rising: the ego closes up toward the aggressive target | A+N |
| H2-opening-easing | theta_A < theta <= theta_N, nu > eps_v, d < -eps_a, nu' > eps_v | rises slowly to the normal target | N |
| H2-opening-matched | theta_A < theta <= theta_N, nu > eps_v, abs(d) <= eps_a | rises to the normal target | N |
| H2-opening-leadharder | theta_A < theta <= theta_N, nu > eps_v, d > eps_a | rises fast past normal toward conservative | N+C |
| H3-closing-egoharder | theta > theta_N, nu < -eps_v, d < -eps_a | falls fast through normal toward aggressive | A+N |
| H3-closing-matched | theta > theta_N, nu < -eps_v, abs(d) <= eps_a | falls toward the normal target | N |
| H3-closing-easing | theta > theta_N, nu < -eps_v, d > eps_a, nu' < -eps_v | falls slowly: the ego brakes to keep it long | N+C |
| H3-closing-reversing | theta > theta_N, nu < -eps_v, d > eps_a, nu' >= -eps_v | stops falling: a long headway is kept | C |
| H3-steady-egoharder | theta > theta_N, abs(nu) <= eps_v, d < -eps_a | starts to fall toward the normal target | N |
| H3-steady-matched | theta > theta_N, abs(nu) <= eps_v, abs(d) <= eps_a | held above normal, at or toward conservative | N+C |
| H3-steady-leadharder | theta > theta_N, abs(nu) <= eps_v, d > eps_a | starts to rise toward the conservative target | C |
| H3-opening-reversing | theta > theta_N, nu > eps_v, d < -eps_a, nu' <= eps_v | stops rising: the ego closes up toward normal | N |
| H3-opening-easing | theta > theta_N, nu > eps_v, d < -eps_a, nu' > eps_v | rises slowly while the ego follows | N |
| H3-opening-matched | theta > theta_N, nu > eps_v, abs(d) <= eps_a | rises toward the conservative target | C |
| H3-opening-leadharder | theta > theta_N, nu > eps_v, d > eps_a | rises fast toward the conservative target | C |
"""  # noqa: E501 (Markdown table rows: a row cannot be wrapped)

from __future__ import annotations

from dataclasses import dataclass

import polars as pl

from aa_viz.config import STYLES, StylesConfig, TraceLabelConfig
from data_adapters.errors import EmptySelectionError, InvalidValueError
from data_adapters.schema import TRACE_STYLES, require_columns

INPUTS = ("headway", "rel_v", "ego_a", "lead_a")
"""The classifier's inputs, the paper's X(t) (Sec. III-A)."""
TAG_FLAGS = {style: f"is_{style}" for style in STYLES}
BANDS = ("H1", "H2", "H3")
MOTIONS = ("closing", "steady", "opening")
ACTIONS = ("egoharder", "matched", "leadharder", "easing", "reversing")
_SHORT = {"A": "aggressive", "N": "normal", "C": "conservative"}


_BAND_TEXT = {"H1": "theta <= theta_A", "H2": "theta_A < theta <= theta_N", "H3": "theta > theta_N"}
_MOTION_TEXT = {"closing": "nu < -eps_v", "steady": "abs(nu) <= eps_v", "opening": "nu > eps_v"}
_ACTION_TEXT = {
    "egoharder": "d < -eps_a",
    "matched": "abs(d) <= eps_a",
    "leadharder": "d > eps_a",
    ("closing", "easing"): "d > eps_a, nu' < -eps_v",
    ("closing", "reversing"): "d > eps_a, nu' >= -eps_v",
    ("opening", "easing"): "d < -eps_a, nu' > eps_v",
    ("opening", "reversing"): "d < -eps_a, nu' <= eps_v",
}


@dataclass(frozen=True)
class Rule:
    """One leaf of the tree: its branch (band, motion, action), what it leads to, and its tags."""

    band: str
    motion: str
    action: str
    leads_to: str
    tags: tuple[str, ...]

    @property
    def name(self) -> str:
        return f"{self.band}-{self.motion}-{self.action}"

    @property
    def condition(self) -> str:
        action = _ACTION_TEXT.get(self.action) or _ACTION_TEXT[(self.motion, self.action)]
        return f"{_BAND_TEXT[self.band]}, {_MOTION_TEXT[self.motion]}, {action}"

    @property
    def key(self) -> int:
        return (
            BANDS.index(self.band) * 15
            + MOTIONS.index(self.motion) * 5
            + ACTIONS.index(self.action)
        )


def _rule(name: str, tags: str, leads_to: str) -> Rule:
    band, motion, action = name.split("-")
    return Rule(band, motion, action, leads_to, tuple(_SHORT[t] for t in tags.split("+")))


RULES: tuple[Rule, ...] = (
    _rule("H1-closing-egoharder", "A", "falls fast below the aggressive target"),
    _rule("H1-closing-matched", "A", "keeps falling below the aggressive target"),
    _rule("H1-closing-easing", "A+N", "falls more slowly: the ego brakes to lengthen it"),
    _rule("H1-closing-reversing", "N", "stops falling: the ego brakes toward the normal target"),
    _rule("H1-steady-egoharder", "A", "starts to fall below the aggressive target"),
    _rule("H1-steady-matched", "A", "held at the aggressive target"),
    _rule("H1-steady-leadharder", "N", "starts to rise toward the normal target"),
    _rule("H1-opening-reversing", "A", "stops rising: kept at the aggressive target"),
    _rule("H1-opening-easing", "A", "rises slowly: the ego accelerates to stay short"),
    _rule("H1-opening-matched", "N", "rises toward the normal target"),
    _rule("H1-opening-leadharder", "N+C", "rises fast, toward normal and beyond"),
    _rule("H2-closing-egoharder", "A", "falls fast toward the aggressive target"),
    _rule("H2-closing-matched", "A+N", "falls toward the aggressive target"),
    _rule("H2-closing-easing", "N", "falls slowly, settling near normal"),
    _rule("H2-closing-reversing", "N", "stops falling near the normal target"),
    _rule("H2-steady-egoharder", "N", "starts to fall, still near the normal target"),
    _rule("H2-steady-matched", "N", "held near the normal target"),
    _rule("H2-steady-leadharder", "N", "starts to rise to the normal target"),
    _rule(
        "H2-opening-reversing",
        "A+N",
        "stops rising: the ego closes up toward the aggressive target",
    ),
    _rule("H2-opening-easing", "N", "rises slowly to the normal target"),
    _rule("H2-opening-matched", "N", "rises to the normal target"),
    _rule("H2-opening-leadharder", "N+C", "rises fast past normal toward conservative"),
    _rule("H3-closing-egoharder", "A+N", "falls fast through normal toward aggressive"),
    _rule("H3-closing-matched", "N", "falls toward the normal target"),
    _rule("H3-closing-easing", "N+C", "falls slowly: the ego brakes to keep it long"),
    _rule("H3-closing-reversing", "C", "stops falling: a long headway is kept"),
    _rule("H3-steady-egoharder", "N", "starts to fall toward the normal target"),
    _rule("H3-steady-matched", "N+C", "held above normal, at or toward conservative"),
    _rule("H3-steady-leadharder", "C", "starts to rise toward the conservative target"),
    _rule("H3-opening-reversing", "N", "stops rising: the ego closes up toward normal"),
    _rule("H3-opening-easing", "N", "rises slowly while the ego follows"),
    _rule("H3-opening-matched", "C", "rises toward the conservative target"),
    _rule("H3-opening-leadharder", "C", "rises fast toward the conservative target"),
)
"""Every leaf of the tree, in the order of the table above."""


def rule_table() -> pl.DataFrame:
    """RULES as a table: rule, condition, leads_to, tags ("aggressive+normal")."""
    return pl.DataFrame(
        {
            "rule": [r.name for r in RULES],
            "condition": [r.condition for r in RULES],
            "leads_to": [r.leads_to for r in RULES],
            "tags": ["+".join(r.tags) for r in RULES],
        }
    )


# --- classification ---------------------------------------------------------------------------
def _leaf_key(cfg: StylesConfig) -> pl.Expr:
    """Int8 key band*15 + motion*5 + action of the leaf each row falls in (see Rule.key)."""
    theta, nu = pl.col("headway"), pl.col("rel_v")
    d = pl.col("lead_a") - pl.col("ego_a")
    nu_after = nu + cfg.horizon * d

    def count(first: pl.Expr, second: pl.Expr) -> pl.Expr:
        return first.cast(pl.Int8) + second.cast(pl.Int8)

    band = count(theta > cfg.headway_aggressive, theta > cfg.headway_normal)
    motion = count(nu >= -cfg.rel_v_deadband, nu > cfg.rel_v_deadband)
    against = ((d > cfg.accel_deadband) & (nu < -cfg.rel_v_deadband)) | (
        (d < -cfg.accel_deadband) & (nu > cfg.rel_v_deadband)
    )
    reversed_ = nu_after * nu.sign() <= cfg.rel_v_deadband

    def code(action: str) -> pl.Expr:
        return pl.lit(ACTIONS.index(action), dtype=pl.Int8)

    action = (
        pl.when(d.abs() <= cfg.accel_deadband)
        .then(code("matched"))
        .when(against & reversed_)
        .then(code("reversing"))
        .when(against)
        .then(code("easing"))
        .when(d < 0)
        .then(code("egoharder"))
        .otherwise(code("leadharder"))
    )
    return band * pl.lit(15, pl.Int8) + motion * pl.lit(5, pl.Int8) + action


def _rule_names() -> pl.Series:
    """Leaf names indexed by leaf key (null at the keys no leaf uses)."""
    names: list[str | None] = [None] * (len(BANDS) * 15)
    for rule in RULES:
        names[rule.key] = rule.name
    return pl.Series(names, dtype=pl.String)


def classify(
    following: pl.LazyFrame | pl.DataFrame, cfg: StylesConfig = StylesConfig()
) -> pl.LazyFrame:
    """`following` plus is_aggressive, is_normal, is_conservative and rule (the leaf that fired).
    Reads only headway, rel_v, ego_a, lead_a; rows must be finite (see check_inputs)."""
    frame = following.lazy()
    require_columns(frame.collect_schema(), {c: pl.Float64 for c in INPUTS}, "following")
    key = pl.col("_leaf")
    flags = {
        flag: key.is_in([r.key for r in RULES if style in r.tags])
        for style, flag in TAG_FLAGS.items()
    }
    rule = pl.lit(_rule_names()).gather(key)
    return frame.with_columns(_leaf=_leaf_key(cfg)).with_columns(**flags, rule=rule).drop("_leaf")


def check_inputs(following: pl.LazyFrame | pl.DataFrame, source: str = "following") -> int:
    """Row count of `following`; InvalidValueError naming the first row with a null or non-finite
    input, EmptySelectionError when there are no rows."""
    frame = following.lazy()
    require_columns(frame.collect_schema(), {c: pl.Float64 for c in INPUTS}, source)
    bad = {c: pl.col(c).is_null() | ~pl.col(c).is_finite() for c in INPUTS}
    counts = frame.select(
        pl.len().alias("rows"), *[b.sum().alias(c) for c, b in bad.items()]
    ).collect()
    if counts["rows"].item() == 0:
        raise EmptySelectionError(
            source, "has no rows", "ingest data with car-following traces first"
        )
    for column, expr in bad.items():
        if counts[column].item():
            row = frame.with_row_index("row").filter(expr).select("row", column).head(1).collect()
            raise InvalidValueError(
                f"{source}: column {column!r}, row {row['row'].item()}",
                f"{counts[column].item()} null or non-finite values (first: {row[column].item()})",
                "drop or repair those rows before classifying (aa-viz ingest never writes them)",
            )
    return int(counts["rows"].item())


# --- trace labels -----------------------------------------------------------------------------
def label_traces(
    tags: pl.LazyFrame | pl.DataFrame, cfg: TraceLabelConfig = TraceLabelConfig()
) -> pl.DataFrame:
    """TRACE_STYLES: per trace its steps, the share of steps carrying each tag, and the label (the
    largest share if it reaches cfg.min_share, ties broken in cfg.tie_break order; else null)."""
    shares = {style: f"share_{style}" for style in STYLES}
    per_trace = (
        tags.lazy()
        .group_by("trace_id")
        .agg(
            pl.len().cast(pl.Int64).alias("n_steps"),
            *[pl.col(TAG_FLAGS[s]).mean().alias(shares[s]) for s in STYLES],
        )
    )
    top = pl.max_horizontal(*shares.values())
    label = pl.when(top < cfg.min_share).then(None)
    for style in cfg.tie_break:
        label = label.when(pl.col(shares[style]) == top).then(pl.lit(style))
    labelled = per_trace.with_columns(label=label.otherwise(None).cast(pl.String))
    return labelled.select(list(TRACE_STYLES)).sort("trace_id").collect()
