"""Hostile swarm files end in a clean refusal: exit 2 (or 1), within 10 s and 500 MB each.

The cases come from :mod:`hostile_inputs` (numbers, tags, structure, sizes, files). They run
in two worker processes (this file run as a script), each calling ``transformars.cli.main``
in-process on every case and command, under an address-space limit (a runaway allocation
fails there instead of taking the machine) and a per-case alarm of 10 s (a hang guard: a
refusal takes milliseconds). The worker reports per case the exit status, the seconds and
the peak resident memory of the process so far, and whether anything escaped ``main``.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from hostile_inputs import swarm_cases  # noqa: E402

COMMANDS = (("cm",), ("target",), ("plan",))  # infeasible cases: plan only (cm and target answer)
CASE_SECONDS = 10
MEMORY_BYTES = 500 * 1024 * 1024
ADDRESS_SPACE_BYTES = 3 * 1024 ** 3  # virtual: numpy/scipy map far more than they touch
WORKERS = 2


class _Hang(Exception):
    pass


def _alarm(signum, frame):
    raise _Hang()


def _worker(cases: list[dict]) -> list[dict]:
    """Run every case through every command in this process."""
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE_BYTES, ADDRESS_SPACE_BYTES))
    signal.signal(signal.SIGALRM, _alarm)
    from transformars.cli import main

    out = []
    for case in cases:
        for cmd in COMMANDS if case["exits"] == [2] else COMMANDS[2:]:
            err = io.StringIO()
            escaped = None
            signal.alarm(CASE_SECONDS)
            try:
                with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
                    status = main([*cmd, case["path"]])
            except _Hang:
                status, escaped = None, "hang"
            except BaseException as exc:  # noqa: BLE001 - the test reports what escaped
                status, escaped = None, f"{type(exc).__name__}: {str(exc)[:200]}"
            finally:
                signal.alarm(0)
            rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
            out.append({"name": case["name"], "cmd": cmd[0], "status": status,
                        "escaped": escaped, "stderr": err.getvalue()[-300:], "rss": rss,
                        "exits": case["exits"]})
    return out


@pytest.mark.integration
def test_every_hostile_swarm_file_is_refused_cleanly(tmp_path):
    cases = [{"name": c.name, "path": c.path, "exits": list(c.exits)}
             for c in swarm_cases(tmp_path / "cases")]
    assert len(cases) > 450
    chunks = [cases[k::WORKERS] for k in range(WORKERS)]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
           "TRANSFORMARS_CRASH_DIR": str(tmp_path)}
    procs = []
    for k, chunk in enumerate(chunks):
        src = tmp_path / f"chunk{k}.json"
        src.write_text(json.dumps(chunk))
        procs.append(subprocess.Popen([sys.executable, __file__, str(src)], env=env,
                                      stdout=subprocess.PIPE, text=True))
    results = []
    for p in procs:
        stdout, _ = p.communicate(timeout=600)  # hang guard
        assert p.returncode == 0, stdout[-2000:]
        results += json.loads(stdout)
    assert len({(r["name"], r["cmd"]) for r in results}) == len(results) > 3 * 450
    bad = [r for r in results if r["escaped"] or r["status"] not in r["exits"]]
    first = {r["name"]: r for r in reversed(bad)}  # one line per case
    assert not bad, "\n".join(f"{r['name']} {r['cmd']}: status {r['status']}, "
                              f"{r['escaped'] or r['stderr'].strip()}"
                              for r in list(first.values())[:40])
    assert all(r["stderr"].count("\n") <= 2 for r in results)  # one line each, no traceback
    assert max(r["rss"] for r in results) <= MEMORY_BYTES


if __name__ == "__main__":
    print(json.dumps(_worker(json.loads(Path(sys.argv[1]).read_text()))))
