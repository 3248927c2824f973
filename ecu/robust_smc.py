"""The robust sliding-mode slip controller (``[controller] kind = "smc"``, the default).

The paper's design (``ecu.sliding_controller``) computes its equivalent control from the
nominal model at the present slip and relies on a switching gain above App. A's bound to
cover the rest; its discrete limit k T / phi <= 1 and an equivalent control that assumes
the torque acts at once make it lose the slip under a brake lag, a long ECU period or a
car heavier than the model (issue 12's measurements). This design keeps the sliding
variable s = lambda - lambda_d (16) and changes four things:

* **slip target from the road estimate**: lambda_d = -margin lambda*(mu_road), the peak
  slip of Burckhardt's surfaces (Kiencke and Nielsen 2005, Table 7.1) interpolated at the
  observer's road-peak estimate (the best slip differs by surface: 0.03 on ice, 0.17 dry);
  the scenario's schedule is used when ``slip_target = "schedule"``. With the anchored
  reference speed a peak search moves it from there (below).
* **equivalent control at the target**: the torque that holds lambda_d at equilibrium,
  T_ff = (b2N mu_hat(lambda_d) + (1 + lambda_d) dx1)/b3 (eq. 14 with d lambda/dt = 0 and
  dx1 the vehicle's deceleration in rad/s^2), with mu_hat the nominal curve scaled to the
  road estimate. Below the peak the wheel's own slip dynamics are stable, so this term
  alone brings the slip to the target from free rolling, at once and without feedback.
* **a discrete reaching law** (W. Gao, Y. Wang and A. Homaifa, "Discrete-time variable
  structure control systems", IEEE Trans. Ind. Electron. 42(2), 1995): s_{k+1} = (1 - q T)
  s_k - eps T sat(s_k / phi), solved for the torque with the nominal b = b3 / x1, so the
  feedback is (x1 / b3)(q s + eps sat(s / phi)): gain scheduling on speed, since the slip
  dynamics scale with 1 / x1. q T <= q_max_T (< 1) keeps the discrete law convergent at
  any period, and q is below 1 / (3 L) for the loop's delay L (ECU period, the brake's
  believed lag and dead time, and a margin for what the ECU does not know), so 20 ms of
  unknown lag and 5 ms of dead time do not make it oscillate.
* **an integral of s** (PI-like sliding surface, critically damped: ki = q^2 / 4), frozen
  while the request saturates further, which absorbs a wrong mass, inertia or radius.

With the anchored reference speed (``ecu.reference_speed``; ``probe``, docs/MODEL.md
section 2.9) it also makes the releases that reference needs, and keeps a wrong estimate
from leaving the brake off:

* **probes**: the request goes to 0 until the wheel speed levels off, so that the
  observer re-anchors x1 on the free-rolling wheel, when the road estimate falls by
  ``probe_drop`` below the best seen since the slip settled (with the slip estimate held,
  a falling force means the true slip left the peak: the speed estimate drifted, or the
  road changed), when the torque floor has held the request up for a ``floor_probe_s``
  window in which the slip came back by less than 0.01, and once before the speed estimate
  falls below ``confirm_speed_radps`` (where the ECU holds the torque and then hands the
  brake to the driver, and a wrong estimate would lock the wheel of a car still rolling)
  on a road estimate below ``hold_below_mu`` (without the hold, below
  ``confirm_below_mu``). A release lasts at most ``max_release_s``, and, unless the wheel
  levels off at the speed estimate, at least ``late_s`` (a brake slower than believed
  still holds it); a wheel below half the estimate does not end it (one coming up slowly
  from deep slip past a low peak reads flat).
* **a torque floor** outside releases, below what ice takes: the brake is never off for
  long while the car rolls.
* **a low-speed hold** below ``hold_speed_radps`` on a road estimate below
  ``hold_below_mu``, once the probe below the confirmation speed has confirmed the speed:
  the torque that held the slip on target above it, constant (a constant torque holds a
  constant tyre force on the curve's stable side whatever the speed estimate, whose error
  in slip grows towards standstill); a wheel locking under it is released and the hold
  cut (docs/MODEL.md, section 2.9).
* **a reaching boost** from short of the target at the rate the believed delay allows on
  the approach from free rolling, and at ``reach_late`` times the law's rate after it (a
  slip that swings under a brake slower than believed falls short of the target too, and
  the believed delay's rate, up to the equilibrium torque again, turned that into a limit
  cycle); past the target by more than phi the law runs at that later rate too
  (``deep_late``: nearer the peak the wheel's slip dynamics lose their damping); and the
  road estimate through a ``road_tau_s`` filter.
* **a peak search of the slip target** (``search``): the table's target is right on
  Burckhardt's surfaces only, since a road's peak slip does not follow from its peak
  adhesion (the paper's curve on a 0.8 road peaks anywhere from 0.06 to 0.30 in the
  envelope). A perturb-and-observe search (hill climbing on the measured adhesion against
  slip; the local slope dmu/dlambda from two operating points, as in slip-slope friction
  estimation, F. Gustafsson, "Slip-based tire-road friction estimation", Automatica 33(6),
  1997) starts from the table's target ``search_start_s`` after the start or a probe. Each
  step of ``search_step_s`` measures the adhesion over its second half from the vehicle's
  deceleration, (x1 drop / dt - a1 x1^2) / b1N: the matched injection makes x1_hat
  integrate the true deceleration, which does not carry the nominal curve's shape (the road
  estimate does until it has converged, and read as a slope it climbs any curve). Against
  the step before, the target moves towards the rising force when the force changed by
  more than ``search_thr_rel`` times the force times the slip's change (and
  ``search_df_abs``), by ``search_delta`` or, while the slip error's mean is below
  ``search_steady``, the relative slope times ``search_gain`` (at most
  ``search_delta_max``); otherwise it holds. The first step measures, the second explores
  ``search_first`` up from the table's target (``search_first_high`` when the slip error's
  mean stayed below ``search_first_steady`` on a road estimate of ``search_first_mu`` or
  more), or ``search_first_again`` down from the last search's after a probe. When the
  slip error's mean over ``search_osc_tau_s`` exceeds ``search_osc`` the slip cannot be
  held (past the peak the wheel's own dynamics are unstable) and the target steps
  ``search_delta`` down, not below ``search_osc_floor`` of the table's target (a brake
  slower than believed also makes the slip swing). The target stays within
  [``search_min``, ``search_max``], is kept across probes, and the search pauses below
  ``search_min_speed_radps`` (docs/MODEL.md, section 2.9).
* **a fit of the paper's curve through the search's points** (``search_fit``): each step's
  (slip, adhesion), unless the slip could not be held, joins a least-squares fit of mu =
  2 mu_p lambda_p lambda / (lambda_p^2 + lambda^2), a straight line in lambda^2 for
  lambda / mu (``fit_add``), the older points weighted down by ``search_fit_forget`` per
  step. Once its points determine lambda_p the target stays below ``search_fit_cap``
  lambda_p and goes straight up to ``search_fit_up`` lambda_p from below: the curve's
  peak from points on its stable side, without a step past it, where on a curve that
  peaks at a small slip (0.06) the wheel runs away faster than the loop's delay lets the
  law catch it. On Burckhardt's curves, whose shape it is not, the fit puts the peak low
  (0.14 for dry's 0.17, from points below it), so the cap costs them little. The target
  may then lie below the table's least one, ``min_target``, down to ``search_min``, but not
  below the confirmation speed (``confirm_speed_radps``), where the speed estimate's error
  in slip grows with the sensor's noise and a target nearer zero would read a rolling
  wheel as on target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .model import MIN_SPEED_RADPS, slip
from .reference_speed import plateau_periods
from .sliding_controller import ControllerOutput, SlidingControllerParams

# Peak slip against peak adhesion of Burckhardt's surfaces (ice, snow, wet, dry; Kiencke
# and Nielsen 2005, Table 7.1: the curves' maxima), the table a road-identifying ABS uses.
PEAK_SLIP_TABLE: tuple[tuple[float, float], ...] = ((0.050, 0.031), (0.190, 0.061), (0.801, 0.131), (1.170, 0.170))


def peak_slip(mu_road: float) -> float:
    """|lambda*| at road peak adhesion mu_road, linear between the table's surfaces, held beyond."""
    tab = PEAK_SLIP_TABLE
    if mu_road <= tab[0][0]:
        return tab[0][1]
    for (m0, l0), (m1, l1) in zip(tab, tab[1:]):
        if mu_road <= m1:
            return l0 + (l1 - l0) * (mu_road - m0) / (m1 - m0)
    return tab[-1][1]


@dataclass(frozen=True, slots=True)
class RobustSmcParams:
    """q [1/s] reaching rate of s; eps [1/s] switching rate; phi boundary layer [-];
    margin: the target as a fraction of the peak slip; road_target: lambda_d from the road
    estimate (else the schedule); delay_s: the loop delay the ECU believes in (its period,
    the brake's lag and dead time) and unknown_delay_s the margin for the one it does not
    know; q_max_T bounds q T, qL_max bounds q times the loop delay; ki_over_q2 the integral
    gain ki = ki_over_q2 q^2; min_target the least |lambda_d| taken from the road estimate.
    With the anchored reference speed (``probe``; module doc, docs/MODEL.md section 2.9):
    probe_drop, probe_drop_abs: the fall of the road estimate (relative, and absolute for
    its noise: the wheel's acceleration noise over b2N, a large part of ice's 0.05) that
    starts a probe; mu_tau_s: the filter of the road estimate for that test [s];
    settle_s: how long after a probe (or the start) before the road estimate counts as
    the reference [s] (it has converged from the model's 0.7 by then); probe_gap_s: the
    least time between two probes on a fall [s]; confirm_speed_radps, confirm_below_mu:
    below this speed estimate [rad/s], on a road estimate below this, one probe confirms
    the speed; floor_mu: outside a release the request never falls below b2N floor_mu /
    b3, the torque that holds this adhesion on the nominal wheel (0.03: 60 % of ice's
    peak, so a wheel on ice still spins up under it); floor_probe_s: a request held up by
    the floor this long, while the slip came back by less than 0.01 in that time, also
    starts a probe [s];
    tau_f_s, flat_s, rise_tol_radps, rise_tol_rel: the plateau test on the wheel speed, as
    ``ecu.reference_speed``'s (flat_s and the factor 6 longer than the observer's, so the
    observer has anchored when the brake comes back); min_release_s, max_release_s: the
    bounds of a release [s]; late_s: a wheel that levels off below the speed estimate, but
    above half of it, ends the release only this far into it (a brake slower than believed
    holds the wheel flat at its slip until it lets go) [s]; reach_boost: reach the target
    from short of it at the rate the believed delay allows within search_start_s of the
    start or a release, and after it at reach_late times q, at most that rate [-];
    deep_late: past the target by more than phi the law's rate is that later rate, not q;
    road_tau_s: the road estimate reaches the target and the equivalent control through
    this filter [s] (a brake slower than believed makes an application look like a force
    jump for a few periods). The peak search (``search``, with ``probe`` only; module doc):
    search_start_s after the start or a probe [s];
    search_step_s one step [s]; search_delta, search_first, search_first_high,
    search_first_again, search_gain, search_delta_max the step sizes in slip [-],
    search_steady the slip error's mean below which the steps may exceed search_delta [-],
    search_first_steady [-] and search_first_mu [-] the slip error's mean below which and
    the road estimate from which the first exploration is search_first_high;
    search_thr_rel the least relative slope [-] and search_df_abs the least change of
    adhesion [-] that move the target;
    search_min, search_max its bounds [-]; search_min_speed_radps the search pauses below
    [rad/s]; search_osc_tau_s, search_osc the slip error's mean [s], [-] beyond which it
    steps down, not below search_osc_floor of the table's target [-]. The fit (``search_fit``;
    module doc): search_fit_forget the weight of the older points per step [-] (0.7:
    about three points count, the least that determine the curve); search_fit_up,
    search_fit_cap the target's range as fractions of the fit's lambda_p [-] (0.85-0.95:
    98.7-99.9 % of the paper curve's peak, with a margin on the stable side);
    search_fit_spread the least spread of the points' slips that determines it [-]. The
    low-speed hold (with ``probe`` only): hold_speed_radps below it [rad/s] (0: off; at most
    the confirmation speed, whose probe it waits for); hold_tau_s the mean of the request
    it holds, over periods in the boundary layer above it [s]; hold_dump a wheel below
    1 - hold_dump of the speed estimate is locking under the hold: released, and the hold
    cut to hold_cut of its torque [-]; hold_below_mu: on a road estimate at or above this
    neither the hold nor its probe (dry reads 1.17: the probe lengthened its stop, and the
    slip law holds the slip there) [-]."""

    q: float = 40.0
    eps: float = 1.0
    phi: float = 0.02
    margin: float = 0.95
    road_target: bool = True
    delay_s: float = 0.0
    unknown_delay_s: float = 0.025
    q_max_T: float = 0.3
    min_target: float = 0.08
    qL_max: float = 1.0
    ki_over_q2: float = 0.5
    probe: bool = False
    probe_drop: float = 0.05
    probe_drop_abs: float = 0.0025
    confirm_speed_radps: float = 0.0
    settle_s: float = 0.5
    tau_f_s: float = 0.004
    flat_s: float = 0.010
    rise_tol_radps: float = 0.3
    rise_tol_rel: float = 0.003
    min_release_s: float = 0.004
    max_release_s: float = 0.4
    late_s: float = 0.06
    floor_mu: float = 0.03
    mu_tau_s: float = 0.2
    probe_gap_s: float = 0.5
    floor_probe_s: float = 0.3
    reach_boost: bool = True
    reach_late: float = 2.0  # 1: 2 locks beyond the tolerance in seed 15's envelope; 3: 2 in seed 14's
    deep_late: bool = True
    confirm_below_mu: float = 0.4
    road_tau_s: float = 0.02
    search: bool = True
    search_start_s: float = 0.1
    search_step_s: float = 0.08
    search_delta: float = 0.02
    search_first: float = 0.02  # 0.01 read the first slope over half the slip (docs/MODEL.md, section 2.9)
    search_first_high: float = 0.04  # corner grid, lambda_p 0.30: jumps 1.104 -> 1.097, mass -20 % 1.104 -> 1.095
    search_first_mu: float = 0.4  # snow reads 0.25 at 0.2 s, 0.32 with a car 30 % heavier; ice 0.05-0.07
    search_first_steady: float = 0.003
    search_first_again: float = 0.01
    search_thr_rel: float = 0.5
    search_df_abs: float = 0.004
    search_max: float = 0.35
    search_min: float = 0.045  # below min_target: the paper's curve can peak at 0.06 (the fit finds it there)
    search_min_speed_radps: float = 15.0
    search_osc_tau_s: float = 0.2
    search_osc_floor: float = 0.7
    search_osc: float = 0.03
    search_steady: float = 0.01
    search_gain: float = 0.025
    search_delta_max: float = 0.1
    search_fit: bool = True
    search_fit_forget: float = 0.7
    search_fit_up: float = 0.85
    search_fit_cap: float = 0.95
    search_fit_spread: float = 0.005
    hold_speed_radps: float = 0.0
    hold_tau_s: float = 0.3
    hold_cut: float = 0.85
    hold_dump: float = 0.7
    hold_below_mu: float = 0.7


# The peak search's fit of the paper's curve through its points (``fit_add``): the five
# weighted sums (count, x, y, x^2, x y) of x = lambda^2, y = lambda / mu, and the last peak
# slip they determined (0: none yet).
Fit = tuple[float, float, float, float, float, float]
NO_FIT: Fit = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def fit_add(fit: Fit, lam: float, mu: float, forget: float, spread: float) -> Fit:
    """The fit with one more point (|slip| lam, adhesion mu), the older ones weighted down
    by ``forget`` each. The paper's curve mu = 2 mu_p lambda_p lambda / (lambda_p^2 +
    lambda^2) reads lambda / mu = a + b lambda^2 with a = lambda_p / (2 mu_p) and b = 1 /
    (2 mu_p lambda_p): a straight line in lambda^2, fitted by least squares (written out:
    five running sums, no array on the step path), whose peak slip is sqrt(a / b). The
    last peak is kept while the points do not determine a new one (``fit_line``)."""
    x, y = lam * lam, lam / mu
    g = forget
    new = (g * fit[0] + 1.0, g * fit[1] + x, g * fit[2] + y, g * fit[3] + x * x, g * fit[4] + x * y, fit[5])
    a, b = fit_line(new, spread)
    return new if a <= 0.0 else new[:5] + (math.sqrt(a / b),)


def fit_line(fit: Fit, spread: float) -> tuple[float, float]:
    """(a, b) of the fit's line, (0, 0) while its points do not determine it: fewer than
    about three, slips closer together than ``spread``, or a line that is no such curve."""
    n, sx, sy, sxx, sxy, _ = fit
    if n < 2.5:
        return 0.0, 0.0
    mx = sx / n
    var = sxx / n - mx * mx
    if var < 4.0 * spread * spread * mx:  # std of lambda^2 below 2 lambda spread
        return 0.0, 0.0
    b = (sxy / n - mx * sy / n) / var
    a = sy / n - b * mx
    if a <= 0.0 or b <= 0.0:
        return 0.0, 0.0
    return a, b


class RobustSmcState:
    """z the integral's contribution [N m]; n_rel the periods of the open release (0: none);
    n_ok the periods since the last probe; mu_ref the best road estimate since the slip
    settled (0: none yet); x2_f, x2_top, n_flat the plateau test on the wheel speed [rad/s];
    confirmed: the low-speed confirmation was made; mu_f the road estimate filtered over
    mu_tau_s, which the fall is judged on (0: none yet); n_floor the periods the request
    has been held up by the floor, s_floor the sliding variable when that began, or when its
    last floor_probe_s window did; mu_c the
    road estimate the target and the equivalent control use, filtered over road_tau_s
    (0: none yet). The peak search: lam_s its target (0: not started), n_s the periods into
    its step (0: (re)start), f_a and l_a the adhesion and |slip| measured over the last
    step's second half (f_a 0: none yet), d_s the last move (after a restart the
    exploration planned), a_s the slip error's running
    mean, x1_m the speed estimate at the step's middle [rad/s], l_sum the sum of |slip|
    since then; fit the fit of the paper's curve through the steps' points (``Fit``), kept
    across probes; t_f the request the low-speed hold holds [N m] (0: none learnt yet)."""

    __slots__ = ("z", "n_rel", "n_ok", "mu_ref", "x2_f", "x2_top", "n_flat", "confirmed", "mu_f", "n_floor",
                 "s_floor", "mu_c", "lam_s", "n_s", "f_a", "l_a", "d_s", "a_s", "x1_m", "l_sum", "fit", "t_f")  # fmt: skip

    z: float
    n_rel: int
    n_ok: int
    mu_ref: float
    x2_f: float
    x2_top: float
    n_flat: int
    confirmed: bool
    mu_f: float
    n_floor: int
    s_floor: float
    mu_c: float
    lam_s: float
    n_s: int
    f_a: float
    l_a: float
    d_s: float
    a_s: float
    x1_m: float
    l_sum: float
    fit: Fit
    t_f: float

    def __init__(self, z: float = 0.0, n_rel: int = 0, n_ok: int = 0, mu_ref: float = 0.0, x2_f: float = 0.0,
                 x2_top: float = 0.0, n_flat: int = 0, confirmed: bool = False, mu_f: float = 0.0,
                 n_floor: int = 0, s_floor: float = 0.0, mu_c: float = 0.0, lam_s: float = 0.0, n_s: int = 0,
                 f_a: float = 0.0, l_a: float = 0.0, d_s: float = 0.0, a_s: float = 0.0, x1_m: float = 0.0,
                 l_sum: float = 0.0, fit: Fit = NO_FIT, t_f: float = 0.0) -> None:  # fmt: skip
        self.z = z
        self.n_rel = n_rel
        self.n_ok = n_ok
        self.mu_ref = mu_ref
        self.x2_f = x2_f
        self.x2_top = x2_top
        self.n_flat = n_flat
        self.confirmed = confirmed
        self.mu_f = mu_f
        self.n_floor = n_floor
        self.s_floor = s_floor
        self.mu_c = mu_c
        self.lam_s = lam_s
        self.n_s = n_s
        self.f_a = f_a
        self.l_a = l_a
        self.d_s = d_s
        self.a_s = a_s
        self.x1_m = x1_m
        self.l_sum = l_sum
        self.fit = fit
        self.t_f = t_f

    def searched(self, lam_s: float, n_s: int, f_a: float, l_a: float, d_s: float, a_s: float, x1_m: float,
                 l_sum: float, fit: Fit) -> RobustSmcState:  # fmt: skip
        """This state with the peak search's fields replaced."""
        return RobustSmcState(self.z, self.n_rel, self.n_ok, self.mu_ref, self.x2_f, self.x2_top, self.n_flat,
                              self.confirmed, self.mu_f, self.n_floor, self.s_floor, self.mu_c, lam_s, n_s, f_a,
                              l_a, d_s, a_s, x1_m, l_sum, fit, self.t_f)  # fmt: skip


class RobustSmc:
    """See the module doc; ``step`` is pure."""

    def __init__(self, p: SlidingControllerParams, r: RobustSmcParams) -> None:
        self.p = p
        self.r = r
        self.model = p.nominal_model()
        T = p.period_s
        L = T + r.delay_s + r.unknown_delay_s
        q = r.q
        if q * L > r.qL_max:
            q = r.qL_max / L
        if q * T > r.q_max_T:
            q = r.q_max_T / T
        self.q = q
        self.ki = r.ki_over_q2 * q * q
        # Reaching from short of the target (the wheel rolls too freely: its slip dynamics
        # are stable there) at the rate the believed delay allows, without the margin for an
        # unknown one: the stop's first tens of milliseconds count most.
        Lb = T + r.delay_s
        self.q_reach = min(r.qL_max / Lb, r.q_max_T / T) if r.reach_boost else 0.0
        # After the approach (search_start_s from the start or a release) a slip short of the
        # target is a slip that swings under a brake slower than believed as often as a road
        # that got grippier: reach_late times the law's rate, which the unknown delay bounds
        # (and at most q_reach, 0 without the boost: at 5 and 10 ms q_max_T bounds both).
        self.q_late = min(r.reach_late * q, self.q_reach)
        self.q_deep = self.q_late - q if r.deep_late and self.q_late > q else 0.0
        self._a = T / (T + r.tau_f_s)
        self._n_settle = max(1, int(round(r.settle_s / T)))
        self._n_flat = max(1, int(round(r.flat_s / T)))
        self._n_min = max(1, int(round(r.min_release_s / T)))
        self._n_max = max(self._n_min, int(round(r.max_release_s / T)))
        self._n_late = max(1, int(round(r.late_s / T)))
        self._n_gap = max(1, int(round(r.probe_gap_s / T)))
        self._c = T / (T + r.mu_tau_s)
        self._n_floor = max(1, int(round(r.floor_probe_s / T)))
        self._e = T / (T + r.road_tau_s)
        self._h = T / (T + r.search_osc_tau_s)
        self._n_sstart = max(1, int(round(r.search_start_s / T)))
        self._n_sstep = max(1, int(round(r.search_step_s / T)))
        self._hf = T / (T + r.hold_tau_s)
        # The torque floor (outside releases, with the probes only), and the road estimate
        # below which the probe under confirm_speed is made (hold_below_mu with the hold).
        self._floor = self.model.b2N * r.floor_mu / self.model.b3 if r.probe else 0.0
        self._confirm_mu = max(r.confirm_below_mu, r.hold_below_mu) if r.hold_speed_radps > 0.0 else r.confirm_below_mu

    def initial(self) -> RobustSmcState:
        return RobustSmcState()

    def target(self, lambda_d: float, mu_road: float) -> float:
        """The slip target: from the road estimate, or the schedule's."""
        if not self.r.road_target:
            return lambda_d
        mu = mu_road if mu_road == mu_road else self.model.mu_p  # NaN: the nominal road
        # Never closer to zero than min_target: a speed estimate a few per cent off would
        # otherwise read a rolling wheel as on target (ice, whose curve is flat past its
        # 0.03 peak, loses nothing at 0.08; snow 0.4 %).
        lam = self.r.margin * peak_slip(mu)
        return -(lam if lam > self.r.min_target else self.r.min_target)

    def step(self, st: RobustSmcState, x1: float, x2: float, lambda_d: float, dlambda_d: float = 0.0,
             limit_nm: float | None = None, mu_road: float = float("nan")) -> tuple[RobustSmcState, ControllerOutput]:  # fmt: skip
        p, m, r = self.p, self.model, self.r
        lim = p.T_max if limit_nm is None or limit_nm > p.T_max else limit_nm
        if lim < 0.0:
            lim = 0.0
        x1c = x1 if x1 > MIN_SPEED_RADPS else MIN_SPEED_RADPS
        lam = slip(x1, x2)
        mu_c = st.mu_c
        if r.probe and mu_road == mu_road:
            mu_c = mu_road if mu_c == 0.0 else mu_c + self._e * (mu_road - mu_c)
            mu_road = mu_c
        lam_d = self.target(lambda_d, mu_road)
        lam_s, n_s, f_a, l_a = st.lam_s, st.n_s, st.f_a, st.l_a
        d_s, a_s, x1_m, l_sum, fit = st.d_s, st.a_s, st.x1_m, st.l_sum, st.fit
        if r.probe and r.search and r.road_target and mu_road == mu_road:
            lam_s, n_s, f_a, l_a, d_s, a_s, x1_m, l_sum, fit = self._search(st, x1, lam, lam_d, mu_road)  # fmt: skip
            if lam_s > 0.0:
                lam_d = -lam_s
            if x1 < r.confirm_speed_radps and lam_d > -r.min_target:
                # Below the confirmation speed the table's least target again: there the
                # speed estimate's error in slip grows (sensor noise, the tone wheel), and a
                # target nearer zero than that error reads a rolling wheel as on target and
                # leaves the brake at its floor while the car rolls on.
                lam_d = -r.min_target
        s = lam - lam_d
        scale = mu_road / m.mu_p if mu_road == mu_road else 1.0
        mu_now = -m.mu(lam) * scale  # adhesion magnitudes while braking
        mu_d = -m.mu(lam_d) * scale
        decel = m.b1N * mu_now + m.a1 * x1c * x1c  # -dx1/dt [rad/s^2]
        t_ff = (m.b2N * mu_d + (1.0 + lam_d) * decel) / m.b3
        # Only once a probe below confirm_speed has confirmed the speed (a speed estimate
        # drifted low would start the hold with the car still fast), and not on a high road.
        holding = x1 < r.hold_speed_radps and st.t_f > 0.0 and st.confirmed and st.mu_f < r.hold_below_mu
        if r.probe:
            probe = self._probe(st, x1, x2, s, mu_road, holding)
            if probe is not None:
                probe = probe.searched(lam_s, 0, f_a, l_a, 0.0, 0.0, 0.0, 0.0, fit)
                return probe, ControllerOutput(0.0, s, lam, self.q, False, False, lam_d)
        if holding:
            # Below hold_speed the torque that held the slip on target above it, constant:
            # a constant torque holds a constant tyre force on the curve's stable side
            # whatever the speed estimate, whose error in slip grows towards standstill.
            if lam < -r.hold_dump:
                # The wheel locks under it: release (the probe's, which re-anchors the
                # speed estimate) and hold hold_cut of it after.
                rel = _release_start(st, x2, st.confirmed, mu_c, r.hold_cut * st.t_f)
                rel = rel.searched(lam_s, 0, f_a, l_a, 0.0, 0.0, 0.0, 0.0, fit)
                return rel, ControllerOutput(0.0, s, lam, self.q, False, False, lam_d)
            floor = self._floor
            brake = st.t_f if st.t_f > floor else floor
            brake = brake if brake < lim else lim
            new = RobustSmcState(st.z, 0, st.n_ok + 1, st.mu_ref, x2, x2, 0, st.confirmed, st.mu_f, 0, 0.0, mu_c,
                                 lam_s, n_s, f_a, l_a, d_s, a_s, x1_m, l_sum, fit, st.t_f)  # fmt: skip
            return new, ControllerOutput(brake, s, lam, self.q, False, brake >= lim, lam_d)
        sw = s / r.phi if -r.phi < s < r.phi else (1.0 if s > 0.0 else -1.0)
        gain = x1c / m.b3
        brake = t_ff + gain * (self.q * s + r.eps * sw) + st.z
        if s > r.phi and r.probe:
            # At most the equilibrium torque again: an unknown brake lag then overshoots
            # by (boost / J_w) x lag, not by the brake's full torque.
            q_b = self.q_reach if st.n_ok < self._n_sstart else self.q_late
            boost = gain * q_b * (s - r.phi)
            brake += boost if boost < t_ff else (t_ff if t_ff > 0.0 else 0.0)
        elif s < -r.phi and r.probe:
            # Past the target by more than phi the law runs at q_late, not q: nearer the peak
            # the wheel's own slip dynamics lose their damping (past it they are unstable),
            # and the unknown delay bounds that rate the same on both sides.
            brake += gain * self.q_deep * (s + r.phi)
        saturated = brake < 0.0 or brake > lim
        z = st.z
        if not ((brake > lim and s > 0.0) or (brake < 0.0 and s < 0.0)):
            z += p.period_s * gain * self.ki * s
        floor = lim if self._floor > lim else self._floor
        n_floor = st.n_floor + 1 if brake < floor else 0
        s_floor = s if st.n_floor % self._n_floor == 0 else st.s_floor  # per floor_probe_s window
        brake = floor if brake < floor else (lim if brake > lim else brake)
        mu_ref, mu_f = st.mu_ref, st.mu_f
        if mu_road == mu_road:  # unfiltered until settled: it converges from the model's peak then
            mu_f = mu_road if st.n_ok < self._n_settle else mu_f + self._c * (mu_road - mu_f)
        if st.n_ok >= self._n_settle and -r.phi < s < r.phi and mu_f > mu_ref:
            mu_ref = mu_f
        t_f = st.t_f
        if x1 >= r.hold_speed_radps > 0.0 and st.n_ok >= self._n_sstart and -r.phi < s < r.phi:
            t_f = brake if t_f == 0.0 else t_f + self._hf * (brake - t_f)  # on target, for the hold
        # A confirmation that found the car faster than confirm_speed is made again below it.
        confirmed = st.confirmed and x1 < r.confirm_speed_radps
        new = RobustSmcState(z, 0, st.n_ok + 1, mu_ref, x2, x2, 0, confirmed, mu_f, n_floor, s_floor, mu_c,
                             lam_s, n_s, f_a, l_a, d_s, a_s, x1_m, l_sum, fit, t_f)  # fmt: skip
        return new, ControllerOutput(brake, s, lam, self.q, False, saturated, lam_d)

    def _search(self, st: RobustSmcState, x1: float, lam: float, lam_d: float,
                mu_road: float) -> tuple[float, int, float, float, float, float, float, float, Fit]:  # fmt: skip
        """The peak search's fields this period: (lam_s, n_s, f_a, l_a, d_s, a_s, x1_m, l_sum, fit)."""
        r, m = self.r, self.model
        lam_s, n_s, f_a, l_a, d_s = st.lam_s, st.n_s, st.f_a, st.l_a, st.d_s
        if st.n_ok < self._n_sstart or x1 < r.search_min_speed_radps:
            return lam_s, 0, f_a, l_a, 0.0, st.a_s, 0.0, 0.0, st.fit
        if n_s == 0:
            # (Re)start from the table's target (or the last search's): the first step measures
            # the adhesion there (f_a = 0: none yet), then one step of search_first, up from
            # the table's target, down from the last search's (after a probe the slip is
            # re-taken at speeds where past the peak the wheel runs away faster).
            if lam_s > 0.0:
                return self._clamp_s(lam_s), 1, 0.0, 0.0, -r.search_first_again, st.a_s, 0.0, 0.0, st.fit
            return self._clamp_s(-lam_d), 1, 0.0, 0.0, r.search_first, st.a_s, 0.0, 0.0, st.fit
        cur = -lam_d if lam_s <= 0.0 else lam_s
        e = -lam - cur
        a_s = st.a_s + self._h * ((e if e > 0.0 else -e) - st.a_s)
        n_s += 1
        x1_m, l_sum = st.x1_m, st.l_sum
        half = self._n_sstep // 2
        if n_s == self._n_sstep - half:
            x1_m, l_sum = x1, 0.0
        elif n_s > self._n_sstep - half:
            l_sum -= lam
        if n_s < self._n_sstep:
            return lam_s, n_s, f_a, l_a, d_s, a_s, x1_m, l_sum, st.fit
        # The adhesion over the step's second half from the vehicle's deceleration: the matched
        # injection makes x1_hat integrate the true deceleration (the road curve's shape does
        # not enter it, while mu_road carries the nominal curve's until it has converged).
        dt = half * self.p.period_s
        f = ((x1_m - x1) / dt - m.a1 * x1 * x1) / m.b1N
        lm = l_sum / half
        move = 0.0
        if a_s > r.search_osc:
            # The slip cannot be held: past the peak the wheel's own dynamics are unstable
            # (or the brake is slower than believed: not below osc_floor of the table's target).
            if lam_s - r.search_delta >= -r.search_osc_floor * lam_d:
                move = -r.search_delta
        elif f_a <= 0.0 or f <= 0.0:
            move = d_s if f > 0.0 else 0.0  # the exploration planned at the (re)start
            if move > 0.0 and a_s < r.search_first_steady and mu_road >= r.search_first_mu:
                # The slip held tightly on a high road: the stable side of a curve whose peak
                # may lie anywhere from 0.06 to 0.30 (the paper's on a 0.8 road), so explore
                # further; a slip that swings (past a low peak), or a low road, keeps the
                # short step.
                move = r.search_first_high
        else:
            dl = lm - l_a
            df = f - f_a
            adl = dl if dl > 0.0 else -dl
            tol = r.search_thr_rel * f * adl
            tol = tol if tol > r.search_df_abs else r.search_df_abs
            if adl >= 0.25 * (d_s if d_s > 0.0 else -d_s) and adl > 0.003:
                # Towards the rising force, by search_delta or more on a steep slope (the
                # relative slope times search_gain, at most search_delta_max).
                up = 1.0 if dl * df > 0.0 else -1.0
                size = r.search_gain * (df if df > 0.0 else -df) / (f * adl)
                size = r.search_delta if size < r.search_delta or a_s > r.search_steady else size
                size = r.search_delta_max if size > r.search_delta_max else size
                if df > tol or df < -tol:
                    move = size * up
        new = lam_s + move
        fit = st.fit
        if r.search_fit and f > 0.0 and lm > 0.005 and a_s <= r.search_osc:
            fit = fit_add(fit, lm, f, r.search_fit_forget, r.search_fit_spread)
            lp = fit[5]  # the last peak the points determined (0: none yet)
            if lp > 0.0:
                # The paper's curve through the steps' points: never past search_fit_cap of
                # its peak slip, and straight to search_fit_up of it from below.
                if new > r.search_fit_cap * lp:
                    new = r.search_fit_cap * lp
                elif new < r.search_fit_up * lp:
                    up = r.search_fit_up * lp
                    new = up if up < new + r.search_delta_max else new + r.search_delta_max
                move = new - lam_s
        return self._clamp_s(new), 1, f, lm, move, a_s, 0.0, 0.0, fit

    def _clamp_s(self, lam_s: float) -> float:
        """The search's target within its bounds."""
        lo, hi = self.r.search_min, self.r.search_max
        return lo if lam_s < lo else (hi if lam_s > hi else lam_s)

    def _probe(self, st: RobustSmcState, x1: float, x2: float, s: float, mu_road: float,
               holding: bool = False) -> RobustSmcState | None:  # fmt: skip
        """The release's state while the brake is to be off this period, else None."""
        r = self.r
        confirmed = st.confirmed
        if st.n_rel == 0:
            # The fall: probe_drop of the reference, plus an absolute floor, probe_drop_abs,
            # for the estimate's noise (the wheel's acceleration noise over b2N), which
            # on ice is a large fraction of the road's 0.05.
            fallen = st.mu_f < (1.0 - r.probe_drop) * st.mu_ref - r.probe_drop_abs
            drop = st.mu_ref > 0.0 and fallen and st.n_ok >= self._n_gap
            # Only on a low road: on a high one a speed estimate drifted low deepens the slip
            # past the peak, where the force falls and the fall test sees it; ice's and
            # snow's curves are flat there.
            low = not confirmed and x1 < r.confirm_speed_radps and st.mu_f < self._confirm_mu
            # Held up by the floor for a whole window in which the slip came back by less than
            # 0.01: a stretch of progress then a stall (a speed estimate drifted high reads a
            # rolling wheel as deep slip) is stuck too.
            stuck = st.n_floor >= self._n_floor and st.n_floor % self._n_floor == 0 and s <= st.s_floor + 0.01
            if holding:
                drop = stuck = False  # the held torque does not follow the road estimate
            if not (drop or low or stuck):
                return None
            confirmed = confirmed or low
            return _release_start(st, x2, confirmed, st.mu_c, st.t_f)
        # In a release: the wheel spins up to the car's speed; end once it levels off.
        x2_f = st.x2_f + self._a * (x2 - st.x2_f)
        x2_top, n_flat = st.x2_top, st.n_flat + 1
        tol = r.rise_tol_radps + r.rise_tol_rel * x2_top
        if x2_f > x2_top + tol:
            x2_top, n_flat = x2_f, 0
        n = st.n_rel + 1
        mu = mu_road if mu_road == mu_road else self.model.mu_p
        # Longer than the observer's plateau (factor 4 there), so it has anchored by now. A
        # wheel flat below the speed estimate may still be held by a brake slower than
        # believed: not before late_s (an envelope draw, dry with 17 ms of unknown lag: a
        # 15 ms release ended on the flat wheel, nothing anchored, and the speed estimate,
        # 6 % high, drifted on to 12 % with the brake at its floor for 0.6 s). Nor ever below
        # half the speed estimate, where the observer does not anchor either: that is a wheel
        # coming up slowly from deep slip past a low peak (the 0.06 curve holds 13 % of its
        # peak at -0.9), which a tone wheel reads as flat, and the brake back on it locks it
        # again (an envelope draw under the low-speed hold: cut four times, to half the peak).
        n_need = plateau_periods(self._n_flat, tol, self.model.b2N * mu * self.p.period_s, 6.0)
        free = x2_f >= x1 - tol or (n >= self._n_late and x2_f >= 0.5 * x1)
        if (n > self._n_min and n_flat > n_need and free) or n > self._n_max:
            return None  # the brake comes back this period
        return RobustSmcState(st.z, n, 0, 0.0, x2_f, x2_top, n_flat, confirmed, st.mu_f, 0, 0.0, st.mu_c, t_f=st.t_f)


def _release_start(st: RobustSmcState, x2: float, confirmed: bool, mu_c: float, t_f: float) -> RobustSmcState:
    """The state of a release's first period (a probe's, or the hold's on a locking wheel):
    the plateau test starts at the wheel speed x2, the road reference and floor counts reset."""
    return RobustSmcState(st.z, 1, 0, 0.0, x2, x2, 0, confirmed, st.mu_f, 0, 0.0, mu_c, t_f=t_f)
