"""Runs `aa-viz` commands for tests/test_run_folder.py, each in its own process forked from this
one, which imported the whole CLI once (a fresh interpreter spends 5-8 s importing torch, polars
and rerun; a fork starts at once). The forked process is the command: it installs the CLI's
signal handlers, writes its files, and dies by SIGKILL like any other process.

Protocol, one JSON object per line on stdin, one answer per line on stdout:
  {"op": "start", "argv": [...], "log": PATH}         -> {"pid": PID}
  {"op": "wait", "pid": PID, "kill_after": S | null}  -> {"code": C, "killed": B, "seconds": S}
`wait` kills the command with SIGKILL when it is still running `kill_after` seconds after its
start; `code` is its exit code (-9 when killed)."""

from __future__ import annotations

import json
import os
import signal
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from aa_viz.cli import build_parser, main

build_parser()  # imports every command module
STARTED: dict[int, float] = {}


def start(argv: list[str], log: str) -> int:
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # the command
        code = 1
        try:
            fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
            os.dup2(fd, 1)
            os.dup2(fd, 2)
            code = main(argv)
        except SystemExit as err:
            code = err.code if isinstance(err.code, int) else 1
        except BaseException as err:  # a traceback is a failure the test reports
            import traceback

            traceback.print_exception(err)
            code = 1
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    STARTED[pid] = time.perf_counter()
    return pid


def wait(pid: int, kill_after: float | None) -> dict:
    killed = False
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if kill_after is not None and time.perf_counter() - STARTED[pid] >= kill_after:
            os.kill(pid, signal.SIGKILL)
            _, status = os.waitpid(pid, 0)
            killed = True
            break
        time.sleep(0.002)
    seconds = time.perf_counter() - STARTED.pop(pid)
    return {"code": os.waitstatus_to_exitcode(status), "killed": killed, "seconds": seconds}


def serve() -> None:
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        request = json.loads(line)
        if request["op"] == "start":
            answer = {"pid": start(request["argv"], request["log"])}
        else:
            answer = wait(request["pid"], request.get("kill_after"))
        print(json.dumps(answer), flush=True)


if __name__ == "__main__":
    serve()
