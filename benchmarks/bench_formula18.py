"""How much preload does the paper's formula (18) demand over the exact minimum?

For each grasp, a preload direction d strictly inside the cones (the force-closure preload of
``rg.force_closure``) is scaled by

* the corrected formula (18) (the paper prints it without the mu on m_i; see the errata
  page of the documentation): lambda_18 = max_i 2 max(-mu m_i, M_i) /
  ((1 - s_i) mu d_i^n);
* the printed formula (18): max(-m_i, M_i) — sufficient or not, checked by ``rg.certify``;
* the exact minimal scale along d: ``rg.min_preload(direction=d)``;

and compared with the exact minimal total preload over all equilibrium preloads
(``rg.min_preload(objective="sum")``). Ratios are of total normal preload sum_i f0_i^n.
"""

from __future__ import annotations

import numpy as np

S2 = 1 / np.sqrt(2)


def _ratios(c, W):
    import robustgrasp as rg

    fc = rg.force_closure(c)
    if not fc.closed:
        return None
    d = np.asarray(fc.preload)
    ni = c.normal_index
    lam18 = float(rg.lemma51_preload(c, W, d))
    lam_pr = float(rg.lemma51_preload(c, W, d, printed=True))
    lam_dir = float(rg.min_preload(c, W, direction=d).value)
    best = float(rg.min_preload(c, W, objective="sum").value)
    tot = d[ni].sum()
    printed_ok = rg.certify(c, lam_pr * (1 + 1e-9) * d, W).robust
    return dict(
        corrected_over_exact=lam18 * tot / best,
        corrected_over_direction=lam18 / lam_dir,
        direction_over_exact=lam_dir * tot / best,
        printed_sufficient=printed_ok,
    )


def main(quick: bool = False):
    import jax

    jax.config.update("jax_enable_x64", True)
    import robustgrasp as rg

    rows = [
        "| case | grasps | (18) corrected / exact min, median | p90 | max | (18) / exact along "
        "the same direction, median | printed (18) insufficient |",
        "|---|---|---|---|---|---|---|",
    ]
    # the paper's examples (two-finger ellipse grasp, 45 degree chord)
    p = np.array([[1.0, -1.0], [1.0, 1.0]])
    n = np.array([[-S2, S2], [-S2, -S2]])
    for name, W, mus in (
        ("Example 5 (pull-away force)", rg.WrenchSet.point([-1.0, 0, 0]), (1.5, 2.0, 3.0, 5.0)),
        ("Example 6 (torque interval)", rg.WrenchSet.box([0, 0, 0.5], [0, 0, 1.5]),
         (1.5, 2.0, 3.0)),
    ):
        res = [_ratios(rg.Contacts.planar(p, n, mu=mu), W) for mu in mus]
        res = [r for r in res if r]
        rows.append(_row(f"{name}, mu in {mus}", res))
        print(rows[-1], flush=True)
    rng = np.random.default_rng(0)
    count = 60 if quick else 240
    for k, mu_range in ((3, (0.3, 1.0)), (4, (0.3, 1.0)), (3, (2.0, 5.0))):
        res = []
        W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
        while len(res) < count // 3:
            ang = np.sort(rng.uniform(0, 2 * np.pi, k))
            pts = np.stack([np.cos(ang), 0.6 * np.sin(ang)], 1)
            nn = -pts / np.linalg.norm(pts, axis=1, keepdims=True) + 0.3 * rng.normal(size=(k, 2))
            c = rg.Contacts.planar(pts, nn, mu=rng.uniform(*mu_range))
            r = _ratios(c, W)
            if r is not None and np.isfinite(r["direction_over_exact"]):
                res.append(r)
        rows.append(_row(f"random planar k={k}, mu in {mu_range}, box W", res))
        print(rows[-1], flush=True)
    return rows


def _row(name, res):
    a = np.array([r["corrected_over_exact"] for r in res])
    b = np.array([r["corrected_over_direction"] for r in res])
    bad = sum(not r["printed_sufficient"] for r in res)
    return (
        f"| {name} | {len(res)} | {np.median(a):.2f} | {np.percentile(a, 90):.2f} | {a.max():.2f} "
        f"| {np.median(b):.2f} | {bad} / {len(res)} |"
    )


if __name__ == "__main__":
    import sys

    print("\n".join(main(quick="--quick" in sys.argv)))
