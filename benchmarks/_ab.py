"""Same-run A/B timing of a code snippet under two source trees (this one and a baseline).

Each measurement runs in a fresh interpreter (``subprocess``, never a fork of a process that has
imported JAX) with ``PYTHONPATH`` set to one tree's ``src``; the rounds alternate between the
trees (A, B, A, B, ...) so that both see the same load, and each side keeps its best round. The
snippet prints one JSON object on its last line.

The baseline tree is ``--baseline PATH`` (a checkout's ``src`` directory, e.g. the main branch's)
or the environment variable ``ROBUSTGRASP_BASELINE_SRC``; without one only this tree is timed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
THIS_SRC = HERE.parent / "src"


def baseline_src(argv) -> Path | None:
    """The baseline ``src`` directory from ``--baseline PATH`` or the environment, if any."""
    path = None
    if "--baseline" in argv:
        path = argv[argv.index("--baseline") + 1]
    path = path or os.environ.get("ROBUSTGRASP_BASELINE_SRC")
    if not path:
        return None
    p = Path(path)
    if (p / "src" / "robustgrasp").is_dir():
        p = p / "src"
    return p if (p / "robustgrasp").is_dir() else None


def run_snippet(code: str, src: Path, env_extra=None, timeout=900) -> dict:
    """Run ``code`` in a fresh interpreter importing robustgrasp from ``src``; its JSON line."""
    env = dict(os.environ, PYTHONPATH=str(src) + os.pathsep + str(HERE))
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    env.update(env_extra or {})
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=timeout)
    if out.returncode != 0:
        raise RuntimeError(f"snippet failed under {src}:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def ab(code: str, base: Path | None, rounds: int, key: str, better=min, env_extra=None):
    """Alternate ``rounds`` runs per tree; return {"new": best, "base": best or None, "runs"}."""
    res = {"new": None, "base": None, "runs": []}
    for _ in range(rounds):
        for side, src in (("new", THIS_SRC), ("base", base)):
            if src is None:
                continue
            r = run_snippet(code, src, env_extra)
            res["runs"].append((side, r))
            if res[side] is None or better(r[key], res[side][key]) == r[key]:
                res[side] = r
    return res


def load_average() -> str:
    try:
        return " / ".join(f"{x:.1f}" for x in os.getloadavg())
    except OSError:
        return "?"
