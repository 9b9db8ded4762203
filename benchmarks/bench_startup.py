"""Start-up and sampling, against a baseline tree in the same run.

* **first design in a fresh process**: a new interpreter with an empty persistent compilation
  cache runs the demo's first synthesis (ellipse a = 0.05 m, b = 0.025 m, k = 3, mu = 0.5,
  kappa = inf, W the box |f_x|, |f_y| <= 1 N, |tau| <= 0.02 N m; the default search), certified:
  wall time from interpreter start, its CPU time (user + sys of the process: on a shared machine
  less noisy than wall time), the ``import robustgrasp`` part, the number of XLA programs
  compiled (``jax_log_compiles``) and their total compile time; then a second design in the same
  process (seed 1, warm caches; it may compile the engine's fallback LP of the final solve).
  Then the whole ``robustgrasp demo`` (both designs and the margins tables) as a separate fresh
  process.
* **sampling**: candidates per second of the planar screening kernel (the score of one CEM batch:
  contacts from the shape, bound, exact max-objective LP, compiled with the search kernels'
  options), batch 4096, best of repeats.

Baseline: ``--baseline PATH`` (another checkout's ``src``) or ``ROBUSTGRASP_BASELINE_SRC``. Each
measurement is a fresh interpreter; rounds alternate between the trees.

Usage: ``python benchmarks/bench_startup.py [--quick] [--demo] [--baseline PATH] [--rounds R]``
(``--demo`` adds the whole demo, a few minutes per round on a shared machine).
"""

from __future__ import annotations

import sys
import tempfile

from _ab import ab, baseline_src, load_average

FIRST = r"""
import time; T0 = time.perf_counter()
import logging, json
import robustgrasp as rg
T1 = time.perf_counter()
import jax
compiles = []
class H(logging.Handler):
    def emit(self, rec):
        m = rec.getMessage()
        if m.startswith("Finished XLA compilation"):
            compiles.append(float(m.rsplit(" in ", 1)[1].split()[0]))
logging.getLogger("jax._src.dispatch").addHandler(H())
logging.getLogger("jax._src.interpreters.pxla").addHandler(H())
jax.config.update("jax_log_compiles", True)
logging.getLogger("jax").setLevel(logging.WARNING)
shape = rg.shapes.Ellipse(0.05, 0.025)
W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
d = rg.synthesize(rg.GraspProblem(shape, 3, W, mu=0.5), seed=0)
T2 = time.perf_counter()
assert d.certified
import os; cpu = os.times()
T3 = time.perf_counter()
d2 = rg.synthesize(rg.GraspProblem(shape, 3, W, mu=0.5), seed=1)
warm = time.perf_counter() - T3
print(json.dumps(dict(first=T2 - T0, imp=T1 - T0, n_compiles=len(compiles),
                      compile_s=sum(compiles), value=float(d.value), cpu=cpu.user + cpu.system,
                      warm=warm)))
"""

DEMO = r"""
import time, json, subprocess, sys, os
t = time.perf_counter()
subprocess.run([sys.executable, "-c", "from robustgrasp.cli import main; import sys; "
                "sys.exit(main(['demo', '--no-progress', '--out', sys.argv[1]]))",
                os.path.join(os.environ["ROBUSTGRASP_JAX_CACHE"], "demo.png")],
               check=True, stdout=subprocess.DEVNULL)
print(json.dumps(dict(demo=time.perf_counter() - t)))
"""

SAMPLING = r"""
import json, math, time
import jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
import robustgrasp as rg
from robustgrasp import _synthesis as S
from robustgrasp._numerics import soa_jit
shape = rg.shapes.Ellipse(0.05, 0.025)
W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
cfg = S._make_config(shape, 3, "point", math.inf, "max", "pyramid", 8, True, 0.5)
mu = jnp.full(3, 0.5)
kernel = lambda p: S._evaluate(lambda q: S._make_contacts(shape, q, None, mu, "point"), p, W,
                               cfg)[0]
import inspect
# the compiler options of the search's vertex-enumeration kernels (a tree without the option: its
# soa_jit defaults)
f = (soa_jit(kernel, loop_emitters=True) if "loop_emitters" in inspect.signature(
    soa_jit).parameters else soa_jit(kernel))
B = {B}
P = jax.random.uniform(jax.random.PRNGKey(0), (B, 3))
v = f(P).block_until_ready()
best = 1e9
for _ in range({REPS}):
    t = time.perf_counter(); f(P).block_until_ready(); best = min(best, time.perf_counter() - t)
print(json.dumps(dict(rate=B / best, checksum=float(jnp.sum(jnp.where(jnp.isfinite(v), v, 0))),
                      n_finite=int(jnp.sum(jnp.isfinite(v))))))
"""


def main(argv):
    quick = "--quick" in argv
    rounds = int(argv[argv.index("--rounds") + 1]) if "--rounds" in argv else (1 if quick else 2)
    base = baseline_src(argv)
    rows = [f"machine shared with other jobs (load average {load_average()} at the end); best "
            f"of {rounds} alternating fresh processes per side", ""]
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(ROBUSTGRASP_JAX_CACHE=tmp, JAX_COMPILATION_CACHE_DIR="")
        first = ab(FIRST, base, rounds, "first", env_extra=env)
        demo = ab(DEMO, base, rounds, "demo", env_extra=env) if "--demo" in argv else None
    code = SAMPLING.replace("{B}", "1024" if quick else "4096").replace("{REPS}", "5")
    samp = ab(code, base, rounds + 1, "rate", better=max)
    rows += ["| quantity | this tree | baseline | this / baseline | target |",
             "|---|---|---|---|---|"]

    def row(name, res, key, fmt, target, higher=False):
        n, b = res["new"][key], (res["base"] or {}).get(key)
        ratio = "-" if b is None else f"{(n / b if higher else b / n):.2f}x"
        rows.append(f"| {name} | {fmt(n)} | {'-' if b is None else fmt(b)} | {ratio} | "
                    f"{target} |")

    def secs(x):
        return f"{x:.2f} s"

    row("first design, fresh process, empty cache", first, "first", secs, "<= 4 s")
    row("  its CPU time (user + sys, all threads: less sensitive to the load)", first, "cpu",
        secs, "")
    row("  of which import robustgrasp", first, "imp", secs, "")
    row("second design in the same process (seed 1, warm)", first, "warm", secs, "< 1 s")
    row("  XLA programs compiled", first, "n_compiles", str, "")
    row("  total XLA compile time", first, "compile_s", secs, "")
    if demo:
        row("whole `robustgrasp demo` (2 designs + margins)", demo, "demo", secs, "")
    row("sampling, candidates / s (planar ellipse k = 3, |W| = 8, max)", samp, "rate",
        lambda x: f"{x:,.0f}", ">= 2e5", higher=True)
    rows.append("")
    rows.append(f"values of the first design: {first['new']['value']:.6g} N (this tree)"
                + (f", {first['base']['value']:.6g} N (baseline)" if first["base"] else ""))
    if samp["base"]:
        rows.append(f"sampling checksums (sum of the finite values; finite count): "
                    f"{samp['new']['checksum']:.12g} ({samp['new']['n_finite']}) vs "
                    f"{samp['base']['checksum']:.12g} ({samp['base']['n_finite']})")
    rows.append("(ratios: time baseline / this tree, rate this tree / baseline; > 1 is faster)")
    return rows


if __name__ == "__main__":
    print("\n".join(main(sys.argv[1:])))
