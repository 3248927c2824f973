"""docs/figures/observer_gains.png: why the paper's constant-gain sliding observer (eq. 36,
``adapt = false``) converges on Fig. 8 only when its adhesion curve is the road's, and the
gain interval it needs (docs/MODEL.md, section 8.3).

(a) The equilibrium the constant-gain observer settles at, whatever its gains: with the
controller holding the *estimated* slip at the target lambda_d, the true slip solves
mu_road(lambda) = mu_model(lambda_d), and x1_hat / x1 - 1 = (1 + lambda) / (1 + lambda_d) - 1.
(b) The x1 error's decay rate sigma on the surface, eq. (8.3) of MODEL.md, against slip,
for the calibrated car: positive on the stable branch only (with lambda_p = 0.17, -0.2 is past
the peak and sigma < 0).
(c) Measured: |v_est - v| / v on paper-fig8-calibrated for several injection ratios rho, with
the observer's curve peak at the road's 0.8 and at 0.7.

Run: ``ABS_BENCH_PURE=1 .venv/bin/python docs/figures/make_observer_gains.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from scenarios.reader import load  # noqa: E402
from tools.sim.offline import bus_quantiser, simulate  # noqa: E402


def mu(lam: np.ndarray | float, mu_p: float, lp: float) -> np.ndarray | float:
    """The paper's curve for braking slip magnitude lam >= 0 (returns |mu|)."""
    return 2 * mu_p * lp * lam / (lp**2 + lam**2)


def dmu(lam: np.ndarray | float, mu_p: float, lp: float) -> np.ndarray | float:
    return 2 * mu_p * lp * (lp**2 - lam**2) / (lp**2 + lam**2) ** 2


def equilibrium_error(lam_d: float, mu_model: float, mu_road: float, lp: float) -> float:
    """x1_hat / x1 - 1 at the constant-gain observer's equilibrium, the controller holding
    the estimated slip at lam_d (magnitudes); nan when the road cannot match the model."""
    target = mu(lam_d, mu_model, lp)
    if target > mu_road:
        return float("nan")
    # mu_road 2 lp x / (lp^2 + x^2) = target, the root on the stable branch (x < lp):
    lam = lp * (mu_road - np.sqrt(mu_road**2 - target**2)) / target
    return (1 - lam) / (1 - lam_d) - 1


def fig8_run(rho: float, mu_model: float) -> tuple[np.ndarray, np.ndarray]:
    doc = load("paper-fig8-calibrated")
    o = doc.data["observer"]
    h2 = float(o["h2"].split()[0])
    k2 = float(o["k2"].split()[0])
    doc = doc.with_values("observer", mu_p_model=mu_model, h1=f"{rho * h2} 1/s", k1=f"{rho * k2} rad/s^2")
    c = simulate(doc, quantiser=bus_quantiser()).columns
    m = c["v_mps"] > 1.0
    return c["t_s"][m], np.abs(c["v_est_mps"][m] - c["v_mps"][m]) / c["v_mps"][m]


def main() -> None:
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    lam_d = np.linspace(0.02, 0.28, 120)
    for lp, style in ((0.29, "-"), (0.17, "--")):
        e = [equilibrium_error(x, 0.7, 0.8, lp) for x in lam_d]
        ax[0].plot(-lam_d, 100 * np.array(e), style, label=f"model 0.7 on road 0.8, lambda_p = {lp}")
    ax[0].axhspan(-2, 2, color="g", alpha=0.1, label="+-2 % (the claim)")
    ax[0].axvline(-0.2, color="grey", lw=0.6)
    ax[0].axvline(-0.1, color="grey", lw=0.6)
    ax[0].set_xlabel("target slip lambda_d (held by the controller on the estimate)")
    ax[0].set_ylabel("x1_hat / x1 - 1 [%]")
    ax[0].set_title("(a) equilibrium error, any constant gains")

    doc = load("paper-fig8-calibrated")
    v = doc.data["vehicle"]
    r_w = float(v["r_w"].split()[0])
    M = float(v["M_v"].split()[0])
    J = float(v["J_w"].split()[0])
    g = 9.81
    b1N, b2N = g / r_w, r_w * M * g / 4 / J
    lam = np.linspace(0.0, 0.4, 200)
    x1 = 25.0 / r_w
    for rho in (-b1N / b2N, 0.0, 1.0, 2.5):
        for lp, style in ((0.29, "-"), (0.17, "--")):
            if lp == 0.17 and rho != 2.5:
                continue
            sigma = (b1N + rho * b2N) * dmu(lam, 0.8, lp) * (1 - lam) / x1
            ax[1].plot(-lam, sigma, style, label=f"rho = {rho:.3g}, lambda_p = {lp}")
    ax[1].axhline(0, color="k", lw=0.5)
    ax[1].axvline(-0.2, color="grey", lw=0.6)
    ax[1].set_xlabel("slip")
    ax[1].set_ylabel("sigma [1/s] at 25 m/s")
    ax[1].set_title(f"(b) x1 error decay rate (b1N {b1N:.1f}, b2N {b2N:.0f} 1/s^2)")

    for rho in (-b1N / b2N, 0.0, 1.0, 2.5):
        for mu_model, style in ((0.8, "-"), (0.7, ":")):
            t, e = fig8_run(rho, mu_model)
            ax[2].semilogy(t, np.maximum(e, 1e-5), style, label=f"rho = {rho:.3g}, model peak {mu_model}")
    ax[2].axhline(0.02, color="g", lw=0.8)
    ax[2].axvline(0.5, color="grey", lw=0.6)
    ax[2].set_xlabel("t [s]")
    ax[2].set_ylabel("|v_est - v| / v")
    ax[2].set_title("(c) paper-fig8-calibrated, adapt = false")
    for a in ax:
        a.grid(True, lw=0.3)
        a.legend(fontsize=7)
    fig.tight_layout()
    out = Path(__file__).with_name("observer_gains.png")
    fig.savefig(out, dpi=90)
    print(out)


if __name__ == "__main__":
    main()
