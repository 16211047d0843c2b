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
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import polars as pl

from aa_viz.config import STYLES, StylesConfig, TraceLabelConfig
from aa_viz.errors import OptionError
from aa_viz.runs import Run
from data_adapters.errors import EmptySelectionError, InvalidValueError
from data_adapters.schema import TRACE_STYLES, require_columns

INPUTS = ("headway", "rel_v", "ego_a", "lead_a")
"""The classifier's inputs, the paper's X(t) (Sec. III-A)."""
TAG_FLAGS = {style: f"is_{style}" for style in STYLES}
BANDS = ("H1", "H2", "H3")
MOTIONS = ("closing", "steady", "opening")
ACTIONS = ("egoharder", "matched", "leadharder", "easing", "reversing")
_SHORT = {"A": "aggressive", "N": "normal", "C": "conservative"}

DEFAULT_ACCEL_BINS = np.round(-4.05 + 0.1 * np.arange(82), 10)
"""[m/s^2] acceleration PDF bin edges: 0.1 wide, centred on multiples of 0.1 (the paper's modes)."""
DEFAULT_HEADWAY_BINS = np.round(0.1 * np.arange(51), 10)
"""[s] headway PDF bin edges from 0 to 5 s, 0.1 wide."""


_BAND_TEXT = {"H1": "theta <= theta_A", "H2": "theta_A < theta <= theta_N", "H3": "theta > theta_N"}
_MOTION_TEXT = {"closing": "nu < -eps_v", "steady": "abs(nu) <= eps_v", "opening": "nu > eps_v"}
_ACTION_TEXT = {
    "egoharder": "d < -eps_a", "matched": "abs(d) <= eps_a", "leadharder": "d > eps_a",
    ("closing", "easing"): "d > eps_a, nu' < -eps_v", ("closing", "reversing"): "d > eps_a, nu' >= -eps_v",
    ("opening", "easing"): "d < -eps_a, nu' > eps_v", ("opening", "reversing"): "d < -eps_a, nu' <= eps_v",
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
        return BANDS.index(self.band) * 15 + MOTIONS.index(self.motion) * 5 + ACTIONS.index(self.action)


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
    _rule("H2-opening-reversing", "A+N", "stops rising: the ego closes up toward the aggressive target"),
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
        pl.when(d.abs() <= cfg.accel_deadband).then(code("matched"))
        .when(against & reversed_).then(code("reversing"))
        .when(against).then(code("easing"))
        .when(d < 0).then(code("egoharder"))
        .otherwise(code("leadharder"))
    )
    return band * pl.lit(15, pl.Int8) + motion * pl.lit(5, pl.Int8) + action


def _rule_names() -> pl.Series:
    """Leaf names indexed by leaf key (null at the keys no leaf uses)."""
    names: list[str | None] = [None] * (len(BANDS) * 15)
    for rule in RULES:
        names[rule.key] = rule.name
    return pl.Series(names, dtype=pl.String)


def classify(following: pl.LazyFrame | pl.DataFrame, cfg: StylesConfig = StylesConfig()) -> pl.LazyFrame:
    """`following` plus is_aggressive, is_normal, is_conservative and rule (the leaf that fired).
    Reads only headway, rel_v, ego_a, lead_a; rows must be finite (see check_inputs)."""
    frame = following.lazy()
    require_columns(frame.collect_schema(), {c: pl.Float64 for c in INPUTS}, "following")
    key = pl.col("_leaf")
    flags = {flag: key.is_in([r.key for r in RULES if style in r.tags]) for style, flag in TAG_FLAGS.items()}
    rule = pl.lit(_rule_names()).gather(key)
    return frame.with_columns(_leaf=_leaf_key(cfg)).with_columns(**flags, rule=rule).drop("_leaf")


def check_inputs(following: pl.LazyFrame | pl.DataFrame, source: str = "following") -> int:
    """Row count of `following`; InvalidValueError naming the first row with a null or non-finite
    input, EmptySelectionError when there are no rows."""
    frame = following.lazy()
    require_columns(frame.collect_schema(), {c: pl.Float64 for c in INPUTS}, source)
    bad = {c: pl.col(c).is_null() | ~pl.col(c).is_finite() for c in INPUTS}
    counts = frame.select(pl.len().alias("rows"), *[b.sum().alias(c) for c, b in bad.items()]).collect()
    if counts["rows"].item() == 0:
        raise EmptySelectionError(source, "has no rows", "ingest data with car-following traces first")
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
def label_traces(tags: pl.LazyFrame | pl.DataFrame, cfg: TraceLabelConfig = TraceLabelConfig()) -> pl.DataFrame:
    """TRACE_STYLES: per trace its steps, the share of steps carrying each tag, and the label (the
    largest share if it reaches cfg.min_share, ties broken in cfg.tie_break order; else null)."""
    shares = {style: f"share_{style}" for style in STYLES}
    per_trace = tags.lazy().group_by("trace_id").agg(
        pl.len().cast(pl.Int64).alias("n_steps"),
        *[pl.col(TAG_FLAGS[s]).mean().alias(shares[s]) for s in STYLES],
    )
    top = pl.max_horizontal(*shares.values())
    label = pl.when(top < cfg.min_share).then(None)
    for style in cfg.tie_break:
        label = label.when(pl.col(shares[style]) == top).then(pl.lit(style))
    labelled = per_trace.with_columns(label=label.otherwise(None).cast(pl.String))
    return labelled.select(list(TRACE_STYLES)).sort("trace_id").collect()


# --- statistics -------------------------------------------------------------------------------
@dataclass(frozen=True)
class StyleStats:
    """Per-style statistics of Fig. 3 / Sec. IV-B, as tables (the app, report and CLI read these)."""

    summary: pl.DataFrame
    """style, n_tags, share_of_rows, share_double_tagged, share_braking (ego_a < 0),
    share_accelerating (ego_a > 0), accel_mode [m/s^2], headway_mode [s] (bin centres)."""
    accel_pdf: pl.DataFrame
    """style, bin_left, bin_right, bin_center [m/s^2], density [1/(m/s^2)]; integrates to 1 per style
    over the bins (values outside the bins are left out)."""
    headway_pdf: pl.DataFrame
    """style, bin_left, bin_right, bin_center [s], density [1/s]; as accel_pdf."""
    counts_by_rule: pl.DataFrame
    """rule, tags, n_rows, share_of_rows: every leaf of RULES in table order."""


def _bin_edges(edges: Sequence[float], name: str) -> np.ndarray:
    """`edges` as an array; OptionError unless two or more finite, increasing, evenly spaced."""
    out = np.asarray(edges, dtype=np.float64)
    steps = np.diff(out) if out.ndim == 1 and out.size >= 2 else np.array([])
    even = steps.size > 0 and np.all(steps > 0) and np.allclose(steps, steps[0], rtol=1e-6, atol=0.0)
    if not (even and np.all(np.isfinite(out))):
        raise OptionError(f"option {name}", "must be two or more finite, increasing, evenly spaced bin edges",
                          "give edges such as numpy.arange(-4, 4.01, 0.1)")
    return out


def _pdf(tags: pl.LazyFrame, column: str, edges: np.ndarray) -> pl.LazyFrame:
    """Density per style over the even bins [edges[i], edges[i+1]) of `column`, in one group_by."""
    n_bins, width = len(edges) - 1, (edges[-1] - edges[0]) / (len(edges) - 1)
    index = ((pl.col(column) - edges[0]) / width).floor().cast(pl.Int64)
    counts = (
        tags.select(index.alias("bin"), *TAG_FLAGS.values())
        .filter(pl.col("bin").is_between(0, n_bins - 1))
        .group_by("bin").agg(*[pl.col(f).sum().alias(s) for s, f in TAG_FLAGS.items()])
    )
    bins = pl.LazyFrame({
        "bin": np.arange(n_bins, dtype=np.int64), "bin_left": edges[:-1], "bin_right": edges[1:],
    }).with_columns(bin_center=(pl.col("bin_left") + pl.col("bin_right")) / 2)
    long = (
        bins.join(counts, on="bin", how="left")
        .unpivot(index=["bin", "bin_left", "bin_right", "bin_center"], on=list(STYLES),
                 variable_name="style", value_name="count")
        .with_columns(pl.col("count").fill_null(0))
    )
    width = pl.col("bin_right") - pl.col("bin_left")
    density = (pl.col("count") / (pl.col("count").sum().over("style") * width)).fill_nan(0.0)
    return long.select("style", "bin_left", "bin_right", "bin_center", density.alias("density")).sort(
        pl.col("style").replace_strict(list(STYLES), range(3)), "bin_left",
    )


def pdf_support(pdf: pl.DataFrame, share: float = 1e-3) -> tuple[float, float] | None:
    """[lo, hi] of the bins whose density exceeds `share` of the table's peak (where the PDFs are
    worth drawing), or None when no bin does (an empty table)."""
    peak = pdf["density"].max()
    support = pdf.filter(pl.col("density") > share * (peak or 0.0))
    if support.is_empty():
        return None
    return float(support["bin_left"].min()), float(support["bin_right"].max())


def _mode(pdf: pl.DataFrame, name: str) -> pl.DataFrame:
    """Per style, the centre of the densest bin (the lowest on ties; null for a style with no tags)."""
    return pdf.filter(pl.col("density") > 0).group_by("style").agg(
        pl.col("bin_center").sort_by("density", descending=True, maintain_order=True).first().alias(name)
    )


def _summary(tags: pl.LazyFrame) -> pl.LazyFrame:
    n_flags = pl.sum_horizontal(*[pl.col(f).cast(pl.Int32) for f in TAG_FLAGS.values()])
    rows = []
    for style, flag in TAG_FLAGS.items():
        tagged = pl.col(flag)
        rows.append(tags.select(
            style=pl.lit(style),
            n_tags=tagged.sum().cast(pl.Int64),
            share_of_rows=tagged.mean(),
            share_double_tagged=(tagged & (n_flags > 1)).sum() / tagged.sum(),
            share_braking=(tagged & (pl.col("ego_a") < 0)).sum() / tagged.sum(),
            share_accelerating=(tagged & (pl.col("ego_a") > 0)).sum() / tagged.sum(),
        ))
    return pl.concat(rows).with_columns(pl.col(pl.Float64).fill_nan(None))


def _counts_by_rule(tags: pl.LazyFrame) -> pl.LazyFrame:
    counts = tags.group_by("rule").agg(n_rows=pl.len().cast(pl.Int64))
    return (
        rule_table().lazy().select("rule", "tags")
        .join(counts, on="rule", how="left", maintain_order="left")
        .with_columns(pl.col("n_rows").fill_null(0))
        .with_columns(share_of_rows=pl.col("n_rows") / pl.col("n_rows").sum())
    )


def style_statistics(
    tags: pl.LazyFrame | pl.DataFrame,
    accel_bins: Sequence[float] = DEFAULT_ACCEL_BINS,
    headway_bins: Sequence[float] = DEFAULT_HEADWAY_BINS,
) -> StyleStats:
    """Tag counts, double tags, braking shares, acceleration / headway PDFs and their modes per
    style, and the rows per leaf, all computed in Polars in one collect."""
    frame = tags.lazy()
    summary, accel_pdf, headway_pdf, by_rule = pl.collect_all([
        _summary(frame),
        _pdf(frame, "ego_a", _bin_edges(accel_bins, "accel_bins")),
        _pdf(frame, "headway", _bin_edges(headway_bins, "headway_bins")),
        _counts_by_rule(frame),
    ])
    summary = (
        summary.join(_mode(accel_pdf, "accel_mode"), on="style", how="left", maintain_order="left")
        .join(_mode(headway_pdf, "headway_mode"), on="style", how="left", maintain_order="left")
    )
    return StyleStats(summary, accel_pdf, headway_pdf, by_rule)


# --- filtering for the app --------------------------------------------------------------------
def filter_tags(
    tags: pl.LazyFrame | pl.DataFrame,
    recordings: Sequence[str] | None = None,
    vehicle_classes: Sequence[str] | None = None,
    speed_range: tuple[float, float] | None = None,
    labels: Sequence[str] | None = None,
    trace_styles: pl.LazyFrame | pl.DataFrame | None = None,
) -> pl.LazyFrame:
    """Rows of `tags` from the given recordings and follower classes, with ego_v [m/s] in the
    inclusive speed_range, and from traces whose label (in trace_styles) is one of `labels`.
    None keeps everything for that criterion."""
    frame = tags.lazy()
    if recordings is not None:
        frame = frame.filter(pl.col("recording_id").is_in(list(recordings)))
    if vehicle_classes is not None:
        frame = frame.filter(pl.col("vehicle_class").is_in(list(vehicle_classes)))
    if speed_range is not None:
        frame = frame.filter(pl.col("ego_v").is_between(*speed_range))
    if labels is not None:
        if trace_styles is None:
            raise OptionError("labels", "filtering by trace label needs trace_styles",
                              "pass trace_styles=label_traces(tags) or the run's trace_styles table")
        wanted = trace_styles.lazy().filter(pl.col("label").is_in(list(labels))).select("trace_id")
        frame = frame.join(wanted, on="trace_id", how="semi")
    return frame


# --- a run's classification step --------------------------------------------------------------
def classify_run(
    run: Run, cfg: StylesConfig = StylesConfig(), label_cfg: TraceLabelConfig = TraceLabelConfig(),
) -> StyleStats:
    """Classify the run's `following`: write tags, trace_styles and style_summary, record the step
    in the manifest, and return the statistics."""
    following = run.scan("following", needed_by="aa-viz classify")
    source = str(run.table_path("following"))
    n_rows = check_inputs(following, source)
    require_columns(following.collect_schema(), {"trace_id": pl.String}, source)
    run.write_table("tags", classify(following, cfg))
    tags = run.scan("tags")
    trace_styles = label_traces(tags, label_cfg)
    run.write_table("trace_styles", trace_styles)
    stats = style_statistics(tags)
    run.write_table("style_summary", stats.summary)
    run.record_step(
        "classify",
        config={"styles": cfg, "labels": label_cfg},
        inputs=[run.table_path("following")],
        counts={
            "rows": n_rows,
            "tags": dict(zip(stats.summary["style"], stats.summary["n_tags"], strict=True)),
            "traces": trace_styles.height,
            "labels": dict(trace_styles["label"].fill_null("none").value_counts().iter_rows()),
        },
        outputs=["tags.parquet", "trace_styles.parquet", "style_summary.parquet"],
    )
    return stats
