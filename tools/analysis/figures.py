"""Figures laid out like the paper's: (a) speeds, (b) slip, (c) torque, (d) sliding
variable; with an observer also (e) estimation errors and, for the EKF, (f) covariance."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: these machines have no screen
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def paper_figure(cols: dict[str, np.ndarray], out: Path, *, title: str, phi: float, feedback: str = "state") -> Path:
    """Write the paper-style figure of one run as a PNG and return its path: Fig. 5/6's
    four panels; with an observer also (e) its errors (Fig. 8); with the EKF (f) P (Fig. 7)."""
    t = cols["t_s"]
    observed = feedback != "state"
    panels = 5 + (feedback == "ekf") if observed else 4
    rows = (panels + 1) // 2
    fig, axes = plt.subplots(rows, 2, figsize=(11, 3.0 * rows), sharex=True)
    ax = axes.ravel()

    ax[0].plot(t, cols["omega_v_radps"], label="x1 = w_v")
    ax[0].plot(t, cols["omega_w_radps"], "--", label="x2 = w_w")
    if observed:
        ax[0].plot(t, cols["omega_v_est_radps"], ":", label="x1 estimate")
    ax[0].set_ylabel("rad/s")
    ax[0].set_title("(a) vehicle and wheel speeds")

    ax[1].plot(t, cols["slip"], label="slip (true)")
    if observed:
        ax[1].plot(t, cols["slip_est"], "-.", label="slip (estimated)")
    ax[1].plot(t, cols["slip_target"], ":", label="target")
    ax[1].set_title("(b) wheel slip")
    # Frame the controlled range; a locked wheel after the hand-over (slip -1) runs off it.
    ax[1].set_ylim(max(-1.05, float(np.nanmin(cols["slip_target"])) - 0.15), 0.02)

    ax[2].plot(t, -cols["brake_torque_nm"], label="T = -T_b")
    ax[2].set_ylabel("N m")
    ax[2].set_title("(c) braking torque")

    ax[3].plot(t, cols["s"], label="s")
    ax[3].axhline(phi, color="grey", lw=0.6, ls=":")
    ax[3].axhline(-phi, color="grey", lw=0.6, ls=":")
    ax[3].set_title("(d) sliding variable")
    ax[3].set_ylim(-max(0.15, 5 * phi), max(0.15, 5 * phi))

    if panels >= 5:
        ax[4].plot(t, cols["omega_v_radps"] - cols["omega_v_est_radps"], label="x1 - x1_hat")
        ax[4].plot(t, cols["omega_w_radps"] - cols["omega_w_est_radps"], "--", label="x2 - x2_hat")
        ax[4].set_ylabel("rad/s")
        ax[4].set_title("(e) estimation errors")
    if panels >= 6:
        for name in ("P11", "P12", "P22"):
            ax[5].plot(t, cols[name], label=name)
        ax[5].set_title("(f) covariance")
    for a in ax[:panels]:
        a.grid(True, lw=0.3)
        a.legend(fontsize=7, loc="best")
    for a in ax[panels:]:
        a.set_visible(False)
    for a in ax[max(0, panels - 2):panels]:
        a.set_xlabel("t [s]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
