"""A run folder that never lies (issue 13): stale results are refused or shown as stale, corrupt run
files are one-line errors written before any output, kills and signals leave no debris and no
torn manifest, child servers die with their parent, and concurrent commands never lose a step.

Tiny runs: the highD fixture ingested and classified in-process (12 rows), with hand-made rollouts
recorded in the manifest; the fault-injection test builds a 12-trace run from the bundled sample
through the CLI."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import io
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import polars as pl
import psutil
import pytest
import recording_tables as tables
from explorer_run import write_tiny_run
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from aa_viz.cli import main
from aa_viz.errors import RunFileError, StaleRunError
from aa_viz.runs import MANIFEST, Run
from aa_viz.runs.provenance import fingerprint
from aa_viz.runs.staging import DEBRIS_AGE_S, STAGING_LOCK, STAGING_SUFFIX
from aa_viz.sinks import explorer
from data_adapters.errors import InputError
from data_adapters.schema import ROLLOUT

ROOT = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent
FIXTURE = HERE / "fixtures" / "highd"
SHORT = ["--min-duration-s", "0.16", "--no-progress"]
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


# --- tiny runs ---------------------------------------------------------------------------------
def cli(*argv: str) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of `aa-viz ARGV` in this process."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


def ingest_fixture(out: Path, *extra: str) -> tuple[int, str, str]:
    return cli(
        "ingest", "--source", "highd", "--path", str(FIXTURE), "--out", str(out), *SHORT, *extra
    )


def human_rollouts(following: pl.DataFrame) -> pl.DataFrame:
    """ROLLOUT rows of the recorded drive of each trace (controller "human")."""
    return following.select(
        "trace_id",
        controller=pl.lit("human"),
        style=pl.lit("normal"),
        step=pl.col("step").cast(pl.Int32),
        t=pl.col("t"),
        ego_x=pl.col("ego_x"),
        ego_v=pl.col("ego_v"),
        ego_a=pl.col("ego_a"),
        lead_x=pl.col("lead_x"),
        lead_v=pl.col("lead_v"),
        lead_a=pl.col("lead_a"),
        gap=pl.col("gap"),
        headway=pl.col("headway"),
        jerk=pl.lit(0.0),
        reward_human=pl.lit(None, pl.Float64),
        reward_comfort=pl.lit(0.0),
        cost=pl.lit(0.0),
        lagrange=pl.lit(None, pl.Float64),
    ).select([pl.col(c).cast(t) for c, t in ROLLOUT.items()])


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Path:
    """highD fixture -> ingest -> classify, then splits and rollouts recorded as an evaluate
    step: every table a command reads, all in the manifest."""
    out = tmp_path_factory.mktemp("small") / "run"
    assert ingest_fixture(out)[0] == 0
    assert cli("classify", str(out))[0] == 0
    run = Run.open(out)
    following = run.read("following")
    ids = sorted(following["trace_id"].unique())
    run.write_table("splits", pl.DataFrame({"trace_id": ids, "split": ["test"] * len(ids)}))
    run.write_table("rollouts", human_rollouts(following))
    run.record_step("evaluate", outputs=["splits.parquet", "rollouts.parquet"])
    assert run.stale() == {}
    return out


@pytest.fixture
def run_copy(small, tmp_path) -> Path:
    """A private copy of the small run (mtimes kept, so the manifest's records still match)."""
    target = tmp_path / "run"
    shutil.copytree(small, target)
    return target


def snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """(size, mtime_ns) of every visible file under `folder`."""
    return {
        p.relative_to(folder).as_posix(): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not any(s.startswith(".") for s in p.relative_to(folder).parts)
    }


def one_line_error(code: int, err: str, command: str) -> str:
    assert code == 2, err
    line = err.strip()
    assert "\n" not in line and line.startswith(f"aa-viz {command}: error: "), err
    assert "Fix:" in line and "Traceback" not in line
    return line


def rewrite(path: Path, frame: pl.DataFrame) -> None:
    """Replace a table behind the manifest's back (as a command killed before recording would)."""
    frame.write_parquet(path)


# --- 1. provenance that invalidates ------------------------------------------------------------
def test_reingest_moves_every_downstream_artefact_aside(run_copy):
    run = Run.open(run_copy)
    for rel in ("models/dnn_normal.json", "agents/normal/cdrl/seed_0/best.json", "report.html"):
        (run_copy / rel).parent.mkdir(parents=True, exist_ok=True)
        (run_copy / rel).write_text("{}")
    for rel in ("recordings/rollouts.rrd", "figures/style_pdfs.png", "replay/scene.json"):
        (run_copy / rel).parent.mkdir(parents=True, exist_ok=True)
        (run_copy / rel).write_bytes(b"x")
    for name in ("eval_open_loop", "regressor_history_normal", "training_metrics"):
        run.write_table(name, pl.DataFrame({"x": [1]}))
    run.record_step("fit", outputs=["models/dnn_normal.json"])
    downstream = {
        "tags.parquet",
        "trace_styles.parquet",
        "style_summary.parquet",
        "splits.parquet",
        "rollouts.parquet",
        "eval_open_loop.parquet",
        "regressor_history_normal.parquet",
        "training_metrics.parquet",
        "models",
        "agents",
        "recordings",
        "figures",
        "replay",
        "report.html",
    }
    code, out, _ = ingest_fixture(run_copy)
    assert code == 0
    (stale,) = run_copy.glob("stale-*")
    assert {p.name for p in run_copy.iterdir() if not p.name.startswith(".")} == {
        "following.parquet",
        "tracks.parquet",
        MANIFEST,
        stale.name,
    }
    kept = {p.name for p in stale.iterdir()}
    assert downstream <= kept and {"following.parquet", "tracks.parquet", MANIFEST} <= kept
    assert str(stale) in out and "tags.parquet" in out
    steps = Run.open(run_copy).manifest()["steps"]
    assert [s["command"] for s in steps] == ["ingest", "classify", "evaluate", "fit", "ingest"]
    assert steps[-1]["quarantined"]["folder"] == stale.name
    assert Run.open(run_copy).stale() == {}
    code, _, err = cli("fit", str(run_copy), "--quiet")  # no stale tags to train on: none at all
    assert "tags.parquet: missing" in one_line_error(code, err, "fit")
    assert Run.open(stale).manifest()["steps"][-1]["command"] == "fit"  # the old run, whole


def test_plain_reingest_keeps_the_history_and_moves_nothing(tmp_path):
    out = tmp_path / "run"
    assert ingest_fixture(out)[0] == 0
    assert ingest_fixture(out, "--min-duration-s", "0.08")[0] == 0
    assert not list(out.glob("stale-*"))
    steps = Run.open(out).manifest()["steps"]
    assert [s["command"] for s in steps] == ["ingest", "ingest"] and "quarantined" not in steps[1]


def test_reingest_starts_over_a_run_whose_manifest_is_broken(run_copy):
    (run_copy / MANIFEST).write_text("{not json")
    assert "manifest.json" in one_line_error(*cli("classify", str(run_copy))[::2], "classify")
    assert ingest_fixture(run_copy)[0] == 0
    assert (run_copy / f"{MANIFEST}.invalid").read_text() == "{not json"
    assert [s["command"] for s in Run.open(run_copy).manifest()["steps"]] == ["ingest"]


def test_a_command_refuses_tables_made_from_older_inputs_and_names_the_step(run_copy):
    run = Run.open(run_copy)
    run.write_table("following", run.read("following").head(8))
    run.record_step("subset", {"rows": 8})  # a recorded change: classify's tags are now stale
    stale = run.stale()
    assert stale["tags.parquet"].command == "classify" and "following.parquet" in str(stale)
    for command in ("fit", "train-regressors"):
        code, _, err = cli(command, str(run_copy), "--quiet")
        line = one_line_error(code, err, command)
        assert "tags.parquet: is stale: following.parquet changed after `classify`" in line
        assert f"re-run `aa-viz classify {run_copy}`" in line and "--force" in line
    code, _, err = cli("record", str(run_copy))
    assert "rollouts.parquet: is stale" in one_line_error(code, err, "record")  # from following
    forced = Run.open(run_copy).check("aa-viz fit", {"tags": None}, force=True)
    assert "tags.parquet" in forced  # --force goes past the check (and says what was stale)
    assert cli("classify", str(run_copy))[0] == 0
    assert "tags.parquet" not in Run.open(run_copy).stale()


def test_a_forced_step_takes_its_inputs_as_they_are(run_copy):
    run = Run.open(run_copy)
    run.write_table("following", run.read("following").head(8))
    run.record_step("subset")
    forced = Run.open(run_copy)
    assert "tags.parquet" in forced.check("aa-viz fit", {"tags": None}, force=True)
    (run_copy / "models").mkdir()
    (run_copy / "models" / "idm_mae_normal.json").write_text("{}")
    forced.record_step("fit", outputs=["models/idm_mae_normal.json"])
    assert Run.open(run_copy).last_step("fit")["forced"] is True
    stale = Run.open(run_copy).stale()
    assert "tags.parquet" in stale and "models/idm_mae_normal.json" not in stale


def test_a_table_written_but_never_recorded_is_stale(run_copy):
    # classify killed between writing tags and recording its step
    rewrite(run_copy / "tags.parquet", pl.read_parquet(run_copy / "tags.parquet").head(3))
    code, _, err = cli("fit", str(run_copy), "--quiet")
    line = one_line_error(code, err, "fit")
    assert "is not the file `classify` recorded" in line and "aa-viz classify" in line
    # a table new since the first recorded step, without a record at all
    rewrite(run_copy / "eval_open_loop.parquet", pl.DataFrame({"style": ["normal"]}))
    stale = Run.open(run_copy).stale()
    assert "not recorded in manifest.json" in stale["eval_open_loop.parquet"].reason
    assert stale["eval_open_loop.parquet"].command == "evaluate"


def test_a_run_without_provenance_is_taken_as_it_is(tmp_path):
    older = tmp_path / "older"
    older.mkdir()
    pl.DataFrame({"trace_id": ["a"]}).write_parquet(older / "tags.parquet")
    assert Run.open(older).stale() == {}
    assert Run.open(older).check("aa-viz fit", {"tags": ("trace_id",)}) == {}


def test_explorer_and_report_show_a_stale_run(run_copy):
    from gallery.build_report import build

    (run_copy / "rollouts.parquet").unlink()  # human rows alone are no figure
    run = Run.open(run_copy)
    run.write_table("following", run.read("following").head(8))
    run.record_step("subset")
    lines = explorer.stale_lines(run_copy)
    assert any("tags.parquet" in line and "aa-viz classify" in line for line in lines)
    html = build(Run.open(run_copy)).read_text(encoding="utf-8")
    assert "Stale: " in html and "tags.parquet" in html and f"aa-viz classify {run_copy}" in html
    code, _, err = cli("report", str(run_copy))
    assert code == 0 and "warning: stale: " in err


def test_explorer_data_page_says_which_tables_are_stale(tmp_path):
    from streamlit.testing.v1 import AppTest

    path = write_tiny_run(tmp_path / "tiny")
    at = AppTest.from_file(ROOT / "apps" / "explorer.py", default_timeout=60)
    at.session_state["run_path"] = str(path)
    at.run()
    at.switch_page("app_pages/data.py").run()
    assert not at.exception and not at.warning
    rewrite(path / "trace_styles.parquet", pl.read_parquet(path / "trace_styles.parquet").head(1))
    at.run()
    (warning,) = at.warning
    assert "trace_styles.parquet" in warning.value and "re-run" in warning.value
    (path / MANIFEST).write_text("{")
    at.run()
    assert not at.exception and "manifest.json" in at.error[0].value


# --- 2. one loader for run files ---------------------------------------------------------------
def truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[:1000])


def wrong_schema(path: Path) -> None:
    pl.DataFrame({"trace_id": ["x"], "something": [1.0]}).write_parquet(path)


def invalid_json(path: Path) -> None:
    path.write_text(path.read_text()[:-40])


BAD_FILES = [
    *(("following.parquet", truncate, c) for c in ("info", "classify", "record")),
    *(("tags.parquet", truncate, c) for c in ("fit", "evaluate", "report")),
    *(("rollouts.parquet", truncate, c) for c in ("record", "report")),
    *(("tags.parquet", wrong_schema, c) for c in ("fit", "evaluate", "report")),
    *(("rollouts.parquet", wrong_schema, c) for c in ("record", "report")),
    *(
        (MANIFEST, invalid_json, c)
        for c in ("info", "classify", "fit", "train-regressors", "train-agents", "evaluate")
    ),
    *((MANIFEST, invalid_json, c) for c in ("record", "report")),
]


@pytest.mark.parametrize(("name", "mangle", "command"), BAD_FILES)
def test_a_bad_run_file_is_one_line_and_nothing_is_written(run_copy, name, mangle, command):
    mangle(run_copy / name)
    before = snapshot(run_copy)
    code, _, err = cli(command, str(run_copy), *(["--quiet"] if command in QUIET else []))
    line = one_line_error(code, err, command)
    assert name in line
    assert snapshot(run_copy) == before  # checked before anything was written


QUIET = ("fit", "train-regressors", "train-agents", "evaluate")


def test_wrong_schema_is_named_even_with_force(run_copy):
    wrong_schema(run_copy / "tags.parquet")
    code, _, err = cli("fit", str(run_copy), "--quiet", "--force")
    assert "column 'is_aggressive'" in one_line_error(code, err, "fit")


def test_a_manifest_of_the_wrong_shape_is_one_line(run_copy):
    for text in (
        "[]",
        '{"steps": 3}',
        '{"steps": [{"command": 1}]}',
        '{"steps": [{"command": "x", "writes": {"a": 1}}]}',
    ):
        (run_copy / MANIFEST).write_text(text)
        code, _, err = cli("info", str(run_copy))
        assert MANIFEST in one_line_error(code, err, "info")


def test_out_at_a_file_is_one_line(tmp_path):
    file = tmp_path / "file"
    file.write_text("not a folder")
    code, _, err = ingest_fixture(file)
    assert "is a file, not a folder" in one_line_error(code, err, "ingest")
    code, _, err = cli("ingest", "--out", str(file / "run"), "--no-progress")
    assert "cannot be created" in one_line_error(code, err, "ingest")
    code, _, err = cli("demo", "--out", str(file), "--quiet")
    assert "is a file" in one_line_error(code, err, "demo")
    code, _, err = cli("classify", str(file))
    assert "is a file" in one_line_error(code, err, "classify")
    assert file.read_text() == "not a folder"


# --- 3. signals, staging folders, the manifest with its tables, children -----------------------
@pytest.fixture(scope="module")
def launcher(tmp_path_factory):
    """call(op...) of tests/run_folder_launcher.py: aa-viz commands forked from one process that
    imported the CLI once."""
    logs = tmp_path_factory.mktemp("logs")
    proc = subprocess.Popen(
        [sys.executable, str(HERE / "run_folder_launcher.py")],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        cwd=ROOT,
        env=ENV,
        text=True,
    )
    assert json.loads(proc.stdout.readline()) == {"ready": True}
    count = iter(range(10**6))

    def call(**request):
        proc.stdin.write(json.dumps(request) + "\n")
        proc.stdin.flush()
        return json.loads(proc.stdout.readline())

    def start(argv: list[str]) -> tuple[int, Path]:
        log = logs / f"{next(count)}.log"
        return call(op="start", argv=argv, log=str(log))["pid"], log

    def wait(pid: int, kill_after: float | None = None) -> dict:
        return call(op="wait", pid=pid, kill_after=kill_after)

    yield start, wait
    proc.stdin.close()
    proc.wait(timeout=30)


def wait_for(condition, timeout: float = 30.0, every: float = 0.001) -> None:
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, "timed out"
        time.sleep(every)


def staging_beside(out: Path) -> list[Path]:
    return list(out.parent.glob(f".{out.name}.*{STAGING_SUFFIX}"))


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_sigterm_and_sighup_clean_up_like_ctrl_c(launcher, tmp_path, signum):
    start, wait = launcher
    out = tmp_path / "run"
    pid, log = start(["ingest", "--out", str(out), "--no-progress"])
    wait_for(lambda: staging_beside(out))
    os.kill(pid, signum)
    result = wait(pid)
    assert result["code"] == 128 + signum, log.read_text()
    name = "interrupted" if signum == signal.SIGINT else f"stopped by {signal.Signals(signum).name}"
    assert f"aa-viz ingest: {name}; finished parts are kept" in log.read_text()
    assert not staging_beside(out) and not out.exists()


LOST_IN_A_CALLBACK = """
import signal, sys, time, weakref
from aa_viz.cli import stop_signals

signum, then = int(sys.argv[1]), sys.argv[2]


class Held:
    pass


def callback(ref):  # the signal's handler raises here, where Python ignores exceptions
    signal.raise_signal(signum)


try:
    with stop_signals():
        held = Held()
        ref = weakref.ref(held, callback)
        del held
        if then == "keeps-running":
            for _ in range(3000):
                time.sleep(0.01)
    print("ran to the end")
except KeyboardInterrupt as err:
    print(type(err).__name__, getattr(err, "signum", signal.SIGINT))
"""


@pytest.mark.parametrize("then", ["keeps-running", "ends-at-once"])
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupt_that_lands_in_a_callback_still_stops_the_command(signum, then):
    """Ctrl+C or SIGTERM handled inside a weakref callback (as in importlib's module locks, where
    an ingest once swallowed one and ran to the end) is raised again in the main thread, also
    when the command's block ends right after it."""
    done = subprocess.run(
        [sys.executable, "-c", LOST_IN_A_CALLBACK, str(int(signum)), then],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=ENV,
        timeout=120,
    )
    name = "KeyboardInterrupt" if signum == signal.SIGINT else "Stopped"
    assert done.stdout.split() == [name, str(int(signum))], done.stdout + done.stderr
    assert "Exception ignored" not in done.stderr


def test_a_dead_ingest_staging_folder_is_removed_by_the_next_ingest(launcher, tmp_path):
    start, wait = launcher
    out = tmp_path / "run"
    pid, _ = start(["ingest", "--out", str(out), "--no-progress"])
    wait_for(lambda: staging_beside(out))
    assert wait(pid, kill_after=0.0)["killed"]
    (dead,) = staging_beside(out)
    alive = out.parent / f".{out.name}.living{STAGING_SUFFIX}"  # as a running ingest holds it
    alive.mkdir()
    with open(alive / STAGING_LOCK, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        assert ingest_fixture(out)[0] == 0
        assert staging_beside(out) == [alive] and not dead.exists()
    assert ingest_fixture(out)[0] == 0
    assert not staging_beside(out)


def test_a_dead_writer_s_temporary_file_is_removed_a_living_one_kept(run_copy):
    dead = run_copy / "models" / ".dnn_normal.json.abcd.tmp"
    dead.parent.mkdir(exist_ok=True)
    dead.write_text("half")
    alive = run_copy / ".tags.parquet.efgh.tmp"
    alive.write_text("being written")
    old = time.time() - 10 * DEBRIS_AGE_S
    for path in (dead, alive):
        os.utime(path, (old, old))
    with open(alive) as held:
        fcntl.flock(held, fcntl.LOCK_EX)  # as data_adapters.io.atomic_path holds its file
        Run.open(run_copy)
        assert alive.exists()
    assert not dead.exists()
    Run.open(run_copy)
    assert not alive.exists()


def test_ingest_writes_the_manifest_with_its_tables(tmp_path, monkeypatch):
    from aa_viz.data import ingest as ingest_module

    out = tmp_path / "run"
    assert ingest_fixture(out)[0] == 0
    step = Run.open(out).manifest()["steps"][0]
    assert step["writes"]["following.parquet"] == fingerprint(out / "following.parquet")
    # a re-ingest killed after its manifest, before its following: the run says it is stale
    real = os.replace

    def killed(src, dst):
        if Path(dst) == out / "following.parquet":
            raise KeyboardInterrupt
        real(src, dst)

    monkeypatch.setattr(ingest_module.os, "replace", killed)
    assert ingest_fixture(out, "--recordings", "2")[0] == 130  # other rows: other bytes
    monkeypatch.undo()
    assert not staging_beside(out)
    code, _, err = cli("classify", str(out))
    line = one_line_error(code, err, "classify")
    assert "following.parquet: is stale" in line and f"aa-viz ingest --out {out}" in line


def replay_run(path: Path) -> Path:
    run = Run.create(path)
    run.write_table("rollouts", tables.rollouts())
    run.write_table("following", tables.lengths())
    run.record_step("evaluate", outputs=["rollouts.parquet"])
    return path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGTERM])
def test_the_replay_server_dies_with_its_parent(launcher, tmp_path, signum):
    start, wait = launcher
    port = free_port()
    pid, log = start(["replay", str(replay_run(tmp_path / "run")), "--port", str(port)])
    wait_for(lambda: listening(port), timeout=120, every=0.05)
    (server,) = psutil.Process(pid).children()
    os.kill(pid, signum)
    expected = -9 if signum == signal.SIGKILL else 128 + signum
    try:
        assert wait(pid)["code"] == expected, log.read_text()
        wait_for(lambda: not server.is_running() or server.status() == psutil.STATUS_ZOMBIE, 30)
        wait_for(lambda: not listening(port), timeout=30, every=0.05)
    finally:
        with contextlib.suppress(psutil.Error):
            server.kill()  # only when the test failed


def test_the_explorer_server_is_the_app_process_itself(launcher, tmp_path):
    start, wait = launcher
    port = free_port()
    pid, _ = start(["app", write_tiny_run(tmp_path / "tiny").as_posix(), "--port", str(port)])
    wait_for(lambda: listening(port), timeout=180, every=0.1)
    assert psutil.Process(pid).children(recursive=True) == []  # exec'd: nothing to leave behind
    assert wait(pid, kill_after=0.0)["killed"]
    wait_for(lambda: not listening(port), timeout=30, every=0.05)


# --- 6. the manifest lock ------------------------------------------------------------------------
WRITER = """
import sys
from aa_viz.runs import Run
run = Run(sys.argv[1])
for i in range(int(sys.argv[3])):
    run.record_step("writer-" + sys.argv[2], counts={"i": i})
"""


def test_two_processes_recording_steps_lose_none(tmp_path):
    run = Run.create(tmp_path / "run")
    n = 25
    writers = [
        subprocess.Popen([sys.executable, "-c", WRITER, str(run.path), name, str(n)], env=ENV)
        for name in ("a", "b")
    ]
    assert [w.wait(timeout=300) for w in writers] == [0, 0]
    steps = run.manifest()["steps"]
    assert len(steps) == 2 * n
    for name in ("a", "b"):
        assert [s["counts"]["i"] for s in steps if s["command"] == f"writer-{name}"] == list(
            range(n)
        )


# --- mangled run files: always a typed error --------------------------------------------------
READERS = {
    "following.parquet": "classify",
    "tags.parquet": "fit",
    "trace_styles.parquet": "evaluate",
    "splits.parquet": "train-regressors",
    "rollouts.parquet": "record",
    MANIFEST: "info",
}


@st.composite
def manglings(draw):
    name = draw(st.sampled_from(sorted(READERS)))
    if name == MANIFEST:
        kind = draw(st.sampled_from(["truncate", "garbage prefix", "not utf-8", "wrong shape"]))
    else:
        kind = draw(st.sampled_from(["truncate", "overwrite", "append", "wrong schema", "empty"]))
    return name, kind, draw(st.randoms(use_true_random=False)), draw(st.booleans())


def mangle_file(path: Path, kind: str, rng: random.Random) -> bool:
    """Mangle `path` as `kind` says; True when the result is structurally broken (so even --force
    must fail), False when only its content changed."""
    data = path.read_bytes()
    if kind == "truncate":
        cut = rng.randrange(0, len(data) - 1 if path.suffix == ".json" else len(data))
        path.write_bytes(data[:cut])
        return True
    if kind == "empty":
        path.write_bytes(b"")
        return True
    if kind == "append":
        path.write_bytes(data + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64))))
        return True
    if kind == "wrong schema":
        pl.DataFrame({"nothing": [rng.random()]}).write_parquet(path)
        return True
    if kind == "overwrite":
        at = rng.randrange(len(data))
        width = rng.randrange(1, 33)
        mask = bytes(rng.randrange(1, 256) for _ in range(width))
        chunk = bytes(b ^ m for b, m in zip(data[at : at + width], mask, strict=False))
        path.write_bytes(data[:at] + chunk + data[at + len(chunk) :])
        return at + width > len(data) - 8  # the footer
    if kind == "garbage prefix":
        path.write_bytes(rng.choice([b"x", b"\x00", b"}", b"garbage"]) + data)
        return True
    if kind == "not utf-8":
        at = rng.randrange(len(data))
        path.write_bytes(data[:at] + b"\xff\xfe" + data[at:])
        return True
    shape = rng.choice(["[]", "3", '"text"', '{"steps": {}}', '{"steps": [[]]}', '{"steps": [{}]}'])
    path.write_text(shape)
    return True


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(case=manglings())
def test_a_mangled_run_file_is_always_a_typed_error(small, case):
    name, kind, rng, force = case
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        shutil.copytree(small, run)
        broken = mangle_file(run / name, kind, rng)
        command = READERS[name]
        force = force and broken and name != MANIFEST and command != "info"
        argv = [command, str(run), *(["--quiet"] if command in QUIET else [])]
        code, _, err = cli(*argv, *(["--force"] if force else []))
        assert code == 2, (kind, name, err)
        one_line_error(code, err, command)
        with pytest.raises(InputError):  # and the library's own check raises the typed error
            Run.open(run).check("test", {name.removesuffix(".parquet"): None})


def test_stale_and_unreadable_are_run_errors():
    assert issubclass(StaleRunError, InputError) and issubclass(RunFileError, InputError)


# --- 5. fault injection: SIGKILL at random points of every long command ------------------------
FIT = ["--quiet", "--fit-population", "4", "--fit-generations", "1", "--fit-polish-iterations", "2"]
DNN = ["--quiet", "--profile", "quick", "--dnn-hidden", "16,8", "--dnn-dropout", "0,0"]
AGENTS = [
    *("--quiet", "--style", "normal", "--ego-drl-styles", "", "--episodes", "8"),
    *("--checkpoint-every", "4", "--eval-every", "4", "--n-envs", "2", "--random-episodes", "2"),
    *("--limit-start-episode", "2", "--actor-hidden", "8,8", "--critic-hidden", "8,8"),
    *("--batch-size", "16", "--workers", "1"),
]
LONG_COMMANDS = {
    "ingest": lambda run: ["ingest", "--out", run, "--no-progress"],
    "classify": lambda run: ["classify", run],
    "fit": lambda run: ["fit", run, *FIT],
    "train-regressors": lambda run: ["train-regressors", run, *DNN, "--dnn-max-epochs", "2"],
    "train-agents": lambda run: ["train-agents", run, *AGENTS],
    "evaluate": lambda run: ["evaluate", run, "--quiet"],
    "record": lambda run: ["record", run, "--max-traces", "2"],
    "report": lambda run: ["report", run],
}
KILLS = 10
"""SIGKILLs per command (80 in all), at seeded moments spread uniformly over each command's whole
run, so that reading, computing, writing and recording are each hit in every command."""


def tracked(run: Path) -> list[str]:
    files = [p.name for p in run.glob("*.parquet") if not p.name.startswith(".")]
    for folder in ("models", "agents"):
        files += [
            p.relative_to(run).as_posix()
            for p in (run / folder).rglob("*")
            if p.is_file() and not any(s.startswith(".") for s in p.relative_to(run).parts)
        ]
    return files


def assert_consistent(run: Path, command: str) -> None:
    """Every table readable, the manifest valid, and every file the manifest vouches for either
    the very bytes it recorded or reported stale."""
    for table in run.rglob("*.parquet"):
        if not any(s.startswith(".") for s in table.relative_to(run).parts):
            pl.read_parquet(table)
    manifest = json.loads((run / MANIFEST).read_text(encoding="utf-8"))
    latest = {}
    for step in manifest["steps"]:
        latest.update(step.get("writes") or {})
    stale = Run(run).stale()
    for rel in tracked(run):
        sha = hashlib.sha256((run / rel).read_bytes()).hexdigest()
        if latest.get(rel, {}).get("sha256") != sha:
            assert rel in stale, f"after {command}: {rel} is neither recorded nor stale"


def assert_no_debris(run: Path) -> None:
    assert not staging_beside(run)
    assert not [p for p in run.rglob(".*.tmp")], list(run.rglob(".*.tmp"))


@pytest.mark.slow
def test_sigkill_at_random_points_never_leaves_a_lying_run(launcher, tmp_path):
    """Each long command on a copy of a complete 12-trace run, SIGKILLed KILLS times at seeded
    random moments of its run (uniform over the time it took to build the run): after each kill
    every table reads, the manifest is valid and every file either is what the manifest recorded
    or is reported stale; a re-run then succeeds, leaves no staging folder or temporary file, and
    its outputs are up to date."""
    start, wait = launcher
    base = tmp_path / "base"

    def run_to_end(argv: list[str]) -> float:
        pid, log = start(argv)
        result = wait(pid)
        assert result["code"] == 0, f"{argv}: {log.read_text()[-3000:]}"
        return result["seconds"]

    seconds = {"ingest": run_to_end(LONG_COMMANDS["ingest"](str(base)))}
    run = Run.open(base)
    following = run.read("following")
    ids = sorted(following["trace_id"].unique())
    run.write_table(
        "following", following.filter(pl.col("trace_id").is_in(ids[:: len(ids) // 12][:12]))
    )
    run.record_step("subset", {"traces": 12})
    for name, argv in list(LONG_COMMANDS.items())[1:]:
        seconds[name] = run_to_end(argv(str(base)))
    assert Run.open(base).stale() == {}
    assert_consistent(base, "the base run")

    rng = random.Random(13)
    killed = torn = 0  # kills that hit a running command; that left stale files or a staging
    for name, argv in LONG_COMMANDS.items():
        copy = tmp_path / name
        shutil.copytree(base, copy)
        for _ in range(KILLS):
            pid, log = start(argv(str(copy)))
            result = wait(pid, kill_after=rng.uniform(0.0, seconds[name]))
            assert result["code"] in (0, -9), f"{name}: {log.read_text()[-3000:]}"
            assert_consistent(copy, name)
            killed += result["killed"]
            torn += bool(Run(copy).stale()) or bool(staging_beside(copy))
        time.sleep(DEBRIS_AGE_S)  # what a killed writer left is older than that by the next run
        run_to_end(argv(str(copy)))
        assert_consistent(copy, name)
        assert_no_debris(copy)
        done = Run(copy).manifest()["steps"][-1]
        assert not set(done.get("writes") or {}) & set(Run(copy).stale()), name
    assert killed > len(LONG_COMMANDS) and torn > 0  # the kills did land mid-way
