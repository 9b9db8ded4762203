"""The bound on the natural user path, against a baseline tree in the same run.

``jax.jit(jax.vmap(lambda p, n: rg.polyhedral_bound(rg.grasp_matrix(rg.Contacts.planar(p, n,
mu=0.5)), W)))`` over 10^4 planar k = 3 grasps, |W| = 8 (a box in (f_x, f_y, tau)), float64:
grasps per second (best of repeated ``block_until_ready`` runs after ``.lower().compile()``),
compile time, and the output's size (the ``points`` array alone is 10^4 x 8 x 20 x 6 float64 =
77 MB, so writing it bounds the rate: the "write only" row times a kernel that does nothing but
fill an array of that shape). Baseline: ``--baseline PATH`` (another checkout's ``src``, e.g. the
main branch) or ``ROBUSTGRASP_BASELINE_SRC``; each side runs in fresh interpreters, alternating.

Usage: ``python benchmarks/bench_bound_userpath.py [--quick] [--baseline PATH] [--rounds R]``
"""

from __future__ import annotations

import sys

from _ab import ab, baseline_src, load_average

SNIPPET = r"""
import json, time
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
import robustgrasp as rg
N, REPS = {N}, {REPS}
rng = np.random.default_rng(0)
ang = rng.uniform(0, 2 * np.pi, (N, 3))
p = np.stack([np.cos(ang), np.sin(ang)], -1)
n = -p + 0.3 * rng.normal(size=p.shape)
W = jnp.asarray([[a, b, 0.1 * c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], float)
P, Nn = jnp.asarray(p), jnp.asarray(n)
f = jax.jit(jax.vmap(lambda p, n: rg.polyhedral_bound(
    rg.grasp_matrix(rg.Contacts.planar(p, n, mu=0.5)), W)))
t0 = time.perf_counter(); c = f.lower(P, Nn).compile(); tc = time.perf_counter() - t0
w = jax.jit(jax.vmap(lambda p: jnp.broadcast_to(p[0, 0] * 2.0, (8, 20, 6)))).lower(P).compile()
best, bw = 1e9, 1e9
for _ in range(REPS):
    t0 = time.perf_counter(); jax.block_until_ready(c(P, Nn)); t1 = time.perf_counter()
    jax.block_until_ready(w(P)); t2 = time.perf_counter()
    best, bw = min(best, t1 - t0), min(bw, t2 - t1)
B = c(P, Nn)
print(json.dumps(dict(rate=N / best, compile=tc, write_rate=N / bw,
                      checksum=float(jnp.sum(jnp.abs(jnp.where(B.valid[..., None], B.points,
                                                               0.0)))),
                      n_valid=int(B.valid.sum()))))
"""


def main(argv):
    quick = "--quick" in argv
    rounds = int(argv[argv.index("--rounds") + 1]) if "--rounds" in argv else (1 if quick else 3)
    N = 1000 if quick else 10000
    code = SNIPPET.replace("{N}", str(N)).replace("{REPS}", "5" if quick else "15")
    base = baseline_src(argv)
    res = ab(code, base, rounds, "rate", better=max)
    new, old = res["new"], res["base"]
    rows = [
        f"machine shared with other jobs (load average {load_average()}); best of {rounds} "
        "alternating fresh processes per side",
        "",
        "| path | grasps | grasps/s | compile s | write-only kernel grasps/s | vs baseline |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in (("this tree", new), ("baseline", old)):
        if r is None:
            continue
        ratio = f"{new['rate'] / old['rate']:.2f}x" if old and name == "this tree" else "1.00x"
        rows.append(f"| {name} | {N} | {r['rate']:.3g} | {r['compile']:.2f} | "
                    f"{r['write_rate']:.3g} | {ratio if old else '-'} |")
    if old:
        d = abs(new["checksum"] - old["checksum"]) / max(abs(old["checksum"]), 1e-300)
        rows.append("")
        rows.append(f"sum of valid points, relative difference between the trees: {d:.1e}")
    return rows


if __name__ == "__main__":
    print("\n".join(main(sys.argv[1:])))
