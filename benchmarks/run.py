"""Run every benchmark on purpose (``make bench``) and record the tables in benchmarks/README.md.

Each benchmark runs in a fresh interpreter (subprocess; never a fork of a process that imported
JAX), so compile caches and thread pools do not leak between them. ``--quick`` runs the small
sizes (a smoke test of the benchmark code itself, used by the slow test suite).
"""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHES = [
    ("Bound engine", "bench_bound.py", [], ["--quick"]),
    ("Minimal preload and LP solvers", "bench_preload.py", [], ["--quick"]),
    ("Formula (18) vs the exact minimum", "bench_formula18.py", [], ["--quick"]),
    ("Synthesis", "bench_synthesis.py", [], ["--budget", "3", "--batch", "1024"]),
    ("Spatial preload kernels, batch last", "bench_spatial.py", [], ["--quick"]),
    ("Physics: MJX vs C MuJoCo", "bench_sim.py", [], ["16"]),
    ("Triangle meshes: loading, and synthesis on a mesh vs Sphere", "bench_mesh.py", [],
     ["--quick"]),
    ("Design-space sweeps: executors and store", "bench_sweep.py", [], ["--quick"]),
    ("Margins: designing with load, friction and placement margins vs plain", "bench_margins.py",
     [], ["--quick"]),
]


def machine() -> str:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import jax

    return (
        f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, "
        f"Python {platform.python_version()}, jax {jax.__version__}, "
        f"run {datetime.datetime.now():%Y-%m-%d %H:%M}"
    )


def _tables(out: str) -> list[str]:
    """The markdown tables in a benchmark's output (progress rows before a header are dropped)."""
    lines = out.splitlines()
    tables, i = [], 0
    while i < len(lines):
        if lines[i].startswith("|") and i + 1 < len(lines) and lines[i + 1].startswith("|---"):
            j = i + 2
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            tables.append("\n".join(lines[i:j]))
            i = j
        else:
            i += 1
    return tables


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    quick = "--quick" in argv
    only = [a for a in argv if not a.startswith("--")]
    sections = []
    env = dict(os.environ, PYTHONPATH=str(HERE.parent / "src") + os.pathsep + str(HERE))
    failed = []
    for title, script, full_args, quick_args in BENCHES:
        if only and not any(o in script for o in only):
            continue
        args = quick_args if quick else full_args
        print(f"== {title}: {script} {' '.join(args)}", flush=True)
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, str(HERE / script), *args], capture_output=True, text=True, env=env
        )
        dt = time.perf_counter() - t0
        out = proc.stdout
        print(out, flush=True)
        if proc.returncode != 0:
            print(proc.stderr[-4000:], file=sys.stderr)
            failed.append(script)
        body = "\n\n".join(_tables(out)) or "```\n" + out.strip() + "\n```"
        sections.append(f"## {title}\n\n`{script} {' '.join(args)}` ({dt:.0f} s)\n\n{body}\n")
    if not quick and not only:
        readme = HERE / "README.md"
        text = readme.read_text() if readme.exists() else ""
        head = text.split("<!-- results -->")[0].rstrip() + "\n\n" if text else ""
        readme.write_text(
            head + "<!-- results -->\n\n# Latest results\n\nMachine: " + machine() + "\n\n"
            + "\n".join(sections)
        )
        print(f"wrote {readme}")
    if failed:
        print("FAILED: " + ", ".join(failed), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
