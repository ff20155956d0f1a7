"""Compiled kernels of the plant package: the motor's RK4 (paper eq. 1-5 + mechanics), the eq. 1
dynamics fault f_s, the current-sensor fault chain (eq. 6-7 + per-phase faults) and the plant
and fault-injector stage steps.

Not in the paper (implementation, issue 9). ``InductionMotor.step`` calls :func:`rk4_steps`;
``PlantStage`` (:func:`motor_state`, :func:`plant_step`; ``jit_state`` = :func:`plant_state`,
``jit_advance`` = :func:`plant_advance`), ``SensorFaultInjector.measure``
(:func:`sensor_measure`), ``DynamicsFaultSource`` (:func:`dynamics_value`) and
``InjectorStage`` (:func:`inject`; ``jit_step`` = :func:`inject_step`) call the others, and the
fused closed loop calls the stage kernels: one code path for the nodes, the simulator and the
fused loop. The expressions and their order are those of :func:`imftc_plant.motor.derivatives`
and :func:`imftc_plant.motor.rk4_step` (the readable reference; tests/unit/test_motor_kernel.py
holds the two bitwise equal) and of the Python fault chain they replaced (main at 62cabef; the
refbags, tests/unit/test_plant_kernels.py). numba runs without fastmath: no reassociation, no
fused multiply-add. The signatures are given, so the kernels are compiled (or loaded from
numba's on-disk cache, NUMBA_CACHE_DIR) when this module is imported, before a node announces
itself ready.

Why one module: numba keys a cache entry by the source file of the compiled function only,
and a kernel that calls a kernel of another file carries the callee's code in its own entry;
after an edit of the callee's file the caller's entry is still loaded, stale (measured: a caller
kept returning the old callee's result). Every kernel here calls only kernels of this file.

Plant stage arrays: ``x`` the state (6), ``pc`` constants (``PC_*``: Ts, the RK4 step, the
``parameter_change`` window, Rs and Rr of both rows), ``pix`` the row in force (state) and
contract positions (``PI_*``, built from ``contract.<TOPIC>.idx`` at construction: numba
caches by source file, tests/unit/test_named_fields.py reorders the fields), ``cv`` the
coefficient rows (nominal, changed), ``kb`` RK4 scratch, and the dynamics fault source's
``df``, ``di``.

Faults: the readable definition of the sensor chain, its order and the fault types stays in
faults.py (module docstring, ``SENSOR_FAULTS``); what the active faults of one interval do is
compiled there into the arrays below (:func:`pack_sensor_plans`, :func:`pack_dynamics`). Each
sensor fault type contributes its branch of the chain through an operation code in the plan
(``OP_*``, set by the type's ``add_to``).

Events (kernels returning int64): ``EV_NOISE``, the pre-drawn block of standard normals does
not hold the draws of this sample (the caller refills it from the injector's
``numpy.random.Generator`` and calls again for the same sample); ``EV_NAN_TIME``, t is NaN (the
caller raises). Both are returned before any value of the sample is computed (the plan
selection done before them is idempotent: the second call selects the same plan).

Array layouts (state first, then constants; the int64 header holds the sections' offsets):

* sensor chain ``sf`` (float64): ``SF_*`` header, then the interval bounds, the alpha-beta
  harmonic terms (omega, A, phi), the gain and offset of each plan (3 + 3), the operations'
  parameters (3 each) and one stuck-memory value per fault;
  ``si`` (int64): ``SI_*`` header, then the plan table (``PL_*``, ``PLAN_W`` per plan), the
  operation table (code, phase, fault index), the stuck-memory keep mask (one row of n_faults
  per plan) and the held flags (one per fault);
  ``noise`` (float64): the pre-drawn standard normals, ``si[SI_NIDX]`` the next unused one,
  ``si[SI_NLEN]`` the number held.
* dynamics fault ``df`` (float64): ``DF_*`` header, bounds, components (omega, A, phi);
  ``di`` (int64): ``DI_*`` header, per interval the range of its active faults in the fault
  list, the fault list, per fault the range of its components.
* injector stage: ``pos`` (int64, ``P_*``): the contract positions of the fields it reads and
  writes (built from ``contract.<TOPIC>.idx`` at construction, never frozen here: numba caches
  by source file, tests/unit/test_named_fields.py reorders the fields); ``cst`` = [Ts].
"""
from __future__ import annotations

import math

import numpy as np
from imftc_common.jit import njit

# c[] indices: the MotorCoeffs fields the derivatives use (p as float: p * omega is the same
# product in Python, where the int is converted exactly)
C_A1, C_A2, C_A3, C_A4, C_A5, C_G, C_P, C_KT, C_FV, C_J = range(10)
CONST_LEN = 10
TWO_PI = 2.0 * math.pi
SCRATCH_LEN = 20                 # the four RK4 stages k1..k4 (5 each)

PC_TS, PC_H, PC_START, PC_END = 0, 1, 2, 3       # Ts, Ts / n_sub, parameter_change window
PC_RS, PC_RR = 4, 6                              # Rs, Rr of the rows (nominal, changed)
PC_LEN = 8
PI_SEL, PI_NSUB = 0, 1                           # state: the cv row in force; n_sub
PI_U_A, PI_U_B, PI_T_L = 2, 3, 4                 # VOLTAGE u_alpha, u_beta; LOAD_TORQUE T_L
PI_STATE = 5                                     # MOTOR_STATE i_s_alpha .. theta, torque_e,
PI_LEN = 14                                      # Rs, Rr (9)


def coeff_vector(c) -> np.ndarray:
    """float64[CONST_LEN] of a MotorCoeffs for :func:`rk4_steps`."""
    v = np.empty(CONST_LEN)
    v[C_A1], v[C_A2], v[C_A3], v[C_A4], v[C_A5] = c.a1, c.a2, c.a3, c.a4, c.a5
    v[C_G], v[C_P], v[C_KT], v[C_FV], v[C_J] = c.g, float(c.p), c.k_T, c.f_v, c.J
    return v


EV_NOISE = 1
EV_NAN_TIME = 2

# sensor chain operations, one code per kind of branch (set by the fault types' add_to)
OP_HARMONIC = 1      # m[j] += A sin(omega t + phi)            (params omega, A, phi)
OP_NOISE = 2         # m[j] += std N(0, 1)                      (param std)
OP_HOLD = 3          # m[j] = value frozen at the first active sample (fault i's memory)
OP_SET = 4           # m[j] = value                             (param value)
# position of each operation in the chain of faults.py's module docstring (steps 3-5): the plan
# runs its operations sorted by this, stable, i.e. in fault-list order within a step
CHAIN_STEP = {OP_HARMONIC: 3, OP_NOISE: 4, OP_HOLD: 5, OP_SET: 5}

KIND_NONE = 0        # no active fault: the inputs unchanged
KIND_AB = 1          # only alpha-beta harmonics: eq. 6-7 directly
KIND_PHASE = 2       # the per-phase chain

SF_LO, SF_HI = 0, 1                  # the current plan's interval [lo, hi) (HI = LO + 1)
SF_T, SF_IA, SF_IB = 2, 3, 4         # the last measurement's inputs
SF_MA, SF_MB = 5, 6                  # ... its outputs
SF_E = 7                             # ... its errors e_alpha, e_beta, e_a, e_b, e_c (5)
SF_M = 12                            # scratch: the phase outputs m_a, m_b, m_c (3)
SF_HEAD = 15

SI_PLAN, SI_NIDX, SI_NLEN, SI_REC = 0, 1, 2, 3     # state: plan, noise cursor, measured once
SI_NB, SI_NF = 4, 5                  # number of bounds, of faults
SI_BOUNDS, SI_AB, SI_GO, SI_OPF, SI_STUCK = 6, 7, 8, 9, 10   # offsets in sf
SI_PLANS, SI_OPS, SI_KEEP, SI_HELD = 11, 12, 13, 14           # offsets in si
SI_HEAD = 15
PL_KIND, PL_NACT, PL_AB0, PL_AB1, PL_OP0, PL_OP1, PL_NNOISE = range(7)
PLAN_W = 7

DF_LO, DF_HI = 0, 1                  # the current interval [lo, hi) (HI = LO + 1)
DF_HEAD = 2
DI_CUR, DI_NB, DI_COMPS, DI_SETS, DI_FLIST, DI_FCOMP = range(6)
DI_HEAD = 6

P_I_SA, P_I_SB = 0, 1                # MOTOR_STATE i_s_alpha, i_s_beta
P_M_A, P_M_B, P_M_Z = 2, 3, 4        # CURRENT_MEASURED i_alpha, i_beta, i_zero
P_TRUTH = 5                          # FAULT_TRUTH e_alpha, e_beta, e_a, e_b, e_c, f_s1, f_s2 (7)
POS_LEN = 12


def injector_positions(C) -> np.ndarray:
    """``pos`` of the injector stage from the contract module C (its topics' idx)."""
    s, m, f = C.MOTOR_STATE.idx, C.CURRENT_MEASURED.idx, C.FAULT_TRUTH.idx
    return np.array([s.i_s_alpha, s.i_s_beta, m.i_alpha, m.i_beta, m.i_zero, f.e_alpha,
                     f.e_beta, f.e_a, f.e_b, f.e_c, f.f_s1, f.f_s2], dtype=np.int64)


# --------------------------------------------------------------------------------------------
# Packing (Python, at construction)
# --------------------------------------------------------------------------------------------
def pack_sensor_plans(bounds, plans, n_faults: int):
    """(sf, si, max_noise) of the sensor chain. ``plans[k]`` is the plan of the interval
    [bounds[k-1], bounds[k]) or None; a plan has ``n_active``, ``ab`` ((omega, A, phi), ...),
    ``phase`` (bool), ``gain``, ``offset`` (3 each), ``ops`` ((code, j, i, p0, p1, p2), ...) in
    chain order and ``stuck_ids`` (faults.py ``_Plan``)."""
    nb, npl = len(bounds), len(plans)
    ab = [term for p in plans if p is not None for term in p.ab]
    ops = [op for p in plans if p is not None for op in p.ops]
    off_bounds = SF_HEAD
    off_ab = off_bounds + nb
    off_go = off_ab + 3 * len(ab)
    off_opf = off_go + 6 * npl
    off_stuck = off_opf + 3 * len(ops)
    sf = np.zeros(off_stuck + n_faults)
    off_plans = SI_HEAD
    off_ops = off_plans + PLAN_W * npl
    off_keep = off_ops + 3 * len(ops)
    off_held = off_keep + npl * n_faults
    si = np.zeros(off_held + n_faults, dtype=np.int64)
    si[SI_NB], si[SI_NF] = nb, n_faults
    si[SI_BOUNDS], si[SI_AB], si[SI_GO], si[SI_OPF], si[SI_STUCK] = (
        off_bounds, off_ab, off_go, off_opf, off_stuck)
    si[SI_PLANS], si[SI_OPS], si[SI_KEEP], si[SI_HELD] = off_plans, off_ops, off_keep, off_held
    sf[off_bounds:off_ab] = bounds
    n_ab = n_op = max_noise = 0
    for k, p in enumerate(plans):
        row = off_plans + PLAN_W * k
        si[row + PL_AB0] = si[row + PL_AB1] = n_ab
        si[row + PL_OP0] = si[row + PL_OP1] = n_op
        sf[off_go + 6 * k: off_go + 6 * k + 6] = (1.0, 1.0, 1.0, 0.0, 0.0, 0.0)
        if p is None:
            si[row + PL_KIND] = KIND_NONE
            continue
        si[row + PL_KIND] = KIND_PHASE if p.phase else KIND_AB
        si[row + PL_NACT] = p.n_active
        for term in p.ab:
            sf[off_ab + 3 * n_ab: off_ab + 3 * n_ab + 3] = term
            n_ab += 1
        si[row + PL_AB1] = n_ab
        sf[off_go + 6 * k: off_go + 6 * k + 6] = (*p.gain, *p.offset)
        n_noise = 0
        for code, j, i, *par in p.ops:
            si[off_ops + 3 * n_op: off_ops + 3 * n_op + 3] = (code, j, i)
            sf[off_opf + 3 * n_op: off_opf + 3 * n_op + 3] = par
            n_op += 1
            n_noise += code == OP_NOISE
        si[row + PL_OP1] = n_op
        si[row + PL_NNOISE] = n_noise
        max_noise = max(max_noise, n_noise)
        for i in p.stuck_ids:
            si[off_keep + k * n_faults + i] = 1
    return sf, si, max_noise


def reset_sensor(sf, si) -> None:
    """The chain's state before the first sample (in place): no plan, no memory, no noise."""
    sf[SF_LO], sf[SF_HI] = math.inf, -math.inf        # forces a plan selection first
    si[SI_PLAN] = si[SI_NIDX] = si[SI_NLEN] = si[SI_REC] = 0
    si[si[SI_HELD]: si[SI_HELD] + si[SI_NF]] = 0


def plan_field(si, field: int) -> int:
    """A field (PL_*) of the current plan (Python side: truth(), measure()'s no-fault path)."""
    return int(si[si[SI_PLANS] + PLAN_W * si[SI_PLAN] + field])


def pack_dynamics(bounds, sets, fault_comps):
    """(df, di) of the dynamics fault source. ``sets[k]``: the indices of the faults active on
    interval k; ``fault_comps``: per fault its components ((omega, A, phi), ...)."""
    nb = len(bounds)
    comps = [c for fc in fault_comps for c in fc]
    df = np.zeros(DF_HEAD + nb + 3 * len(comps))
    df[DF_HEAD:DF_HEAD + nb] = bounds
    if comps:
        df[DF_HEAD + nb:] = np.array(comps, dtype=float).ravel()
    flist = [i for s in sets for i in s]
    off_sets = DI_HEAD
    off_flist = off_sets + len(sets) + 1
    off_fcomp = off_flist + len(flist)
    di = np.zeros(off_fcomp + len(fault_comps) + 1, dtype=np.int64)
    di[DI_NB], di[DI_COMPS] = nb, DF_HEAD + nb
    di[DI_SETS], di[DI_FLIST], di[DI_FCOMP] = off_sets, off_flist, off_fcomp
    di[off_sets:off_flist] = np.cumsum([0] + [len(s) for s in sets])
    di[off_flist:off_fcomp] = flist
    di[off_fcomp:] = np.cumsum([0] + [len(fc) for fc in fault_comps])
    reset_dynamics(df, di)
    return df, di


def reset_dynamics(df, di) -> None:
    df[DF_LO], df[DF_HI] = math.inf, -math.inf
    di[DI_CUR] = 0


# --------------------------------------------------------------------------------------------
# Kernels
# --------------------------------------------------------------------------------------------
@njit(cache=True, inline='always')
def _inverse_clarke(i_alpha, i_beta):
    """motor.inverse_clarke (amplitude-invariant, zero-sequence free), same expressions."""
    h = 0.5 * math.sqrt(3.0) * i_beta
    return i_alpha, -0.5 * i_alpha + h, -0.5 * i_alpha - h


@njit(cache=True, inline='always')
def _clarke(i_a, i_b, i_c):
    """motor.clarke (amplitude-invariant), same expressions."""
    return (2.0 / 3.0) * (i_a - 0.5 * i_b - 0.5 * i_c), (i_b - i_c) / math.sqrt(3.0)


@njit(cache=True, inline='always')
def _record(sf, t, i_alpha, i_beta, m_alpha, m_beta, e_a, e_b, e_c):
    sf[SF_T] = t
    sf[SF_IA] = i_alpha
    sf[SF_IB] = i_beta
    sf[SF_MA] = m_alpha
    sf[SF_MB] = m_beta
    sf[SF_E] = m_alpha - i_alpha
    sf[SF_E + 1] = m_beta - i_beta
    sf[SF_E + 2] = e_a
    sf[SF_E + 3] = e_b
    sf[SF_E + 4] = e_c


@njit(cache=True, inline='always')
def _locate(t, f, lo, b, nb):
    """The interval k of t between the sorted bounds f[b:b + nb] (bisect_right), its limits
    [lo, hi) stored in f[lo], f[lo + 1] (-inf / inf outside the bounds); returns k."""
    k = 0
    while k < nb and f[b + k] <= t:
        k += 1
    f[lo] = f[b + k - 1] if k > 0 else -math.inf
    f[lo + 1] = f[b + k] if k < nb else math.inf
    return k


@njit(cache=True)
def _select(t, sf, si):
    """The plan of the interval holding t; a stuck fault that is not active in it forgets its
    frozen value."""
    k = _locate(t, sf, SF_LO, si[SI_BOUNDS], si[SI_NB])
    si[SI_PLAN] = k
    nf = si[SI_NF]
    keep = si[SI_KEEP] + k * nf
    held = si[SI_HELD]
    for i in range(nf):
        if si[held + i] != 0 and si[keep + i] == 0:
            si[held + i] = 0


@njit('int64(f8, f8, f8, f8[::1], i8[::1], f8[::1])', cache=True)
def sensor_measure(t, i_alpha, i_beta, sf, si, noise):
    """Measured current at t: the chain of faults.py (paper eq. 6-7 + per-phase faults).

    Leaves (m_alpha, m_beta) in sf[SF_MA], sf[SF_MB] and the errors (measured - true,
    e_alpha, e_beta, e_a, e_b, e_c) in sf[SF_E:SF_E + 5]; returns 0, or an event code before
    anything of the sample is computed (EV_NAN_TIME, EV_NOISE)."""
    if not (sf[SF_LO] <= t < sf[SF_HI]):
        if math.isnan(t):
            return EV_NAN_TIME
        _select(t, sf, si)
    p = si[SI_PLANS] + PLAN_W * si[SI_PLAN]
    kind = si[p + PL_KIND]
    if kind == KIND_NONE:
        _record(sf, t, i_alpha, i_beta, i_alpha, i_beta, 0.0, 0.0, 0.0)
        sf[SF_E] = 0.0
        sf[SF_E + 1] = 0.0
        si[SI_REC] = 1
        return 0
    if kind == KIND_PHASE and si[SI_NLEN] - si[SI_NIDX] < si[p + PL_NNOISE]:
        return EV_NOISE
    f1 = 0.0
    f2 = 0.0
    ab = si[SI_AB]
    for n in range(si[p + PL_AB0], si[p + PL_AB1]):          # paper eq. 7
        q = ab + 3 * n
        arg = sf[q] * t + sf[q + 2]
        f1 += sf[q + 1] * math.sin(arg)
        f2 += sf[q + 1] * math.cos(arg)
    if kind == KIND_AB:                                        # eq. 6 directly in alpha-beta
        ha, hb, hc = _inverse_clarke(f1, f2)
        _record(sf, t, i_alpha, i_beta, i_alpha + f1, i_beta + f2, ha, hb, hc)
        si[SI_REC] = 1
        return 0
    xa, xb, xc = _inverse_clarke(i_alpha, i_beta)
    if si[p + PL_AB1] > si[p + PL_AB0]:
        ha, hb, hc = _inverse_clarke(f1, f2)
    else:
        ha = hb = hc = 0.0
    go = si[SI_GO] + 6 * si[SI_PLAN]
    m = SF_M
    sf[m] = sf[go] * xa + sf[go + 3] + ha                     # 1. gain, 2. offset, 3. eq. 7
    sf[m + 1] = sf[go + 1] * xb + sf[go + 4] + hb
    sf[m + 2] = sf[go + 2] * xc + sf[go + 5] + hc
    ops = si[SI_OPS]
    opf = si[SI_OPF]
    for n in range(si[p + PL_OP0], si[p + PL_OP1]):          # 3.-5., chain order
        code = si[ops + 3 * n]
        j = m + si[ops + 3 * n + 1]
        r = opf + 3 * n
        if code == OP_HARMONIC:
            sf[j] += sf[r + 1] * math.sin(sf[r] * t + sf[r + 2])
        elif code == OP_NOISE:
            sf[j] += sf[r] * noise[si[SI_NIDX]]
            si[SI_NIDX] += 1
        elif code == OP_HOLD:
            i = si[ops + 3 * n + 2]
            if si[si[SI_HELD] + i] == 0:
                si[si[SI_HELD] + i] = 1
                sf[si[SI_STUCK] + i] = sf[j]
            sf[j] = sf[si[SI_STUCK] + i]
        else:                                                  # OP_SET
            sf[j] = sf[r]
    m_alpha, m_beta = _clarke(sf[m], sf[m + 1], sf[m + 2])
    _record(sf, t, i_alpha, i_beta, m_alpha, m_beta, sf[m] - xa, sf[m + 1] - xb, sf[m + 2] - xc)
    si[SI_REC] = 1
    return 0


@njit('UniTuple(f8, 2)(f8, f8[::1], i8[::1])', cache=True)
def dynamics_value(t, df, di):
    """(f_s1, f_s2) in A/s at t: the eq. 7 waveform of every active dynamics fault, summed per
    fault then over the faults (faults.dynamics_fault's order); paper eq. 1. NaN t gives 0."""
    if not (df[DF_LO] <= t < df[DF_HI]):
        di[DI_CUR] = _locate(t, df, DF_LO, DF_HEAD, di[DI_NB])
    s = di[DI_SETS] + di[DI_CUR]
    if di[s] == di[s + 1]:
        return 0.0, 0.0
    comps = di[DI_COMPS]
    fcomp = di[DI_FCOMP]
    f1 = 0.0
    f2 = 0.0
    for n in range(di[s], di[s + 1]):
        f = di[di[DI_FLIST] + n]
        a = 0.0
        b = 0.0
        for c in range(di[fcomp + f], di[fcomp + f + 1]):
            q = comps + 3 * c
            arg = df[q] * t + df[q + 2]
            a += df[q + 1] * math.sin(arg)
            b += df[q + 1] * math.cos(arg)
        f1 += a
        f2 += b
    return f1, f2


@njit('int64(i8, f8, f8, f8[::1], f8[::1], f8[::1], i8[::1], f8[::1], f8[::1], i8[::1], '
      'i8[::1], f8[::1])', cache=True)
def inject(k, i_alpha, i_beta, meas_out, truth_out, sf, si, noise, df, di, pos, cst):
    """The fault injector's sample k from the true current: /motor/current_measured and
    /fault/truth values into meas_out, truth_out (contract positions in pos); 0 or an event
    code (sensor_measure) before any output or state of the sample is written."""
    t = k * cst[0]
    code = sensor_measure(t, i_alpha, i_beta, sf, si, noise)
    if code != 0:
        return code
    f1, f2 = dynamics_value(t, df, di)
    e = SF_E
    meas_out[pos[P_M_A]] = sf[SF_MA]
    meas_out[pos[P_M_B]] = sf[SF_MB]
    # zero sequence of the three sensors: the true phase currents of the star-connected
    # machine sum to zero, so (m_a + m_b + m_c)/3 is the mean of the sensor errors
    meas_out[pos[P_M_Z]] = (sf[e + 2] + sf[e + 3] + sf[e + 4]) / 3.0
    for n in range(5):
        truth_out[pos[P_TRUTH + n]] = sf[e + n]
    truth_out[pos[P_TRUTH + 5]] = f1
    truth_out[pos[P_TRUTH + 6]] = f2
    return 0


@njit('int64(i8, f8[::1], f8[::1], f8[::1], f8[::1], i8[::1], f8[::1], f8[::1], i8[::1], '
      'i8[::1], f8[::1])', cache=True)
def inject_step(k, motor_state, meas_out, truth_out, sf, si, noise, df, di, pos, cst):
    """``InjectorStage.jit_step``: :func:`inject` on the /motor/state values array."""
    return inject(k, motor_state[pos[P_I_SA]], motor_state[pos[P_I_SB]], meas_out, truth_out,
                  sf, si, noise, df, di, pos, cst)


@njit(cache=True, inline='always')
def _derivatives(c, i_sa, i_sb, phi_ra, phi_rb, omega, u_a, u_b, T_L, f_s1, f_s2, k, o):
    """motor.derivatives into k[o:o+5] (paper eq. 1-2 and J omega' = T_e - T_L - f_v omega)."""
    w_e = c[C_P] * omega
    k[o] = c[C_A1] * i_sa + c[C_A2] * phi_ra + c[C_A3] * w_e * phi_rb + c[C_G] * u_a + f_s1
    k[o + 1] = c[C_A1] * i_sb - c[C_A3] * w_e * phi_ra + c[C_A2] * phi_rb + c[C_G] * u_b + f_s2
    k[o + 2] = c[C_A4] * i_sa + c[C_A5] * phi_ra - w_e * phi_rb
    k[o + 3] = c[C_A4] * i_sb + w_e * phi_ra + c[C_A5] * phi_rb
    T_e = c[C_KT] * (phi_ra * i_sb - phi_rb * i_sa)
    k[o + 4] = (T_e - T_L - c[C_FV] * omega) / c[C_J]


@njit('void(f8[::1], f8[::1], f8, f8, f8, f8, i8, f8, f8, f8[::1])', cache=True)
def rk4_steps(x, c, u_a, u_b, T_L, h, n_sub, f_s1, f_s2, kb):
    """n_sub classical RK4 steps of length h in place on x (6 states, theta wrapped to
    [0, 2 pi)), inputs held (motor.rk4_step, repeated as InductionMotor.step does); kb is
    scratch (SCRATCH_LEN) for the stages k1..k4 = kb[0:5], kb[5:10], kb[10:15], kb[15:20]."""
    hh = 0.5 * h
    s = h / 6.0
    for _ in range(n_sub):
        i1 = x[0]
        i2 = x[1]
        p1 = x[2]
        p2 = x[3]
        w = x[4]
        th = x[5]
        _derivatives(c, i1, i2, p1, p2, w, u_a, u_b, T_L, f_s1, f_s2, kb, 0)
        _derivatives(c, i1 + hh * kb[0], i2 + hh * kb[1], p1 + hh * kb[2], p2 + hh * kb[3],
                     w + hh * kb[4], u_a, u_b, T_L, f_s1, f_s2, kb, 5)
        _derivatives(c, i1 + hh * kb[5], i2 + hh * kb[6], p1 + hh * kb[7], p2 + hh * kb[8],
                     w + hh * kb[9], u_a, u_b, T_L, f_s1, f_s2, kb, 10)
        _derivatives(c, i1 + h * kb[10], i2 + h * kb[11], p1 + h * kb[12], p2 + h * kb[13],
                     w + h * kb[14], u_a, u_b, T_L, f_s1, f_s2, kb, 15)
        for j in range(5):
            x[j] = x[j] + s * (kb[j] + 2.0 * kb[5 + j] + 2.0 * kb[10 + j] + kb[15 + j])
        w2 = w + hh * kb[4]
        w3 = w + hh * kb[9]
        w4 = w + h * kb[14]
        x[5] = (th + s * (w + 2.0 * w2 + 2.0 * w3 + w4)) % TWO_PI


# --------------------------------------------------------------------------------------------
# The plant stage (PlantStage.jit_state / jit_advance)
# --------------------------------------------------------------------------------------------
def plant_positions(C) -> np.ndarray:
    """The contract positions of ``pix`` (PI_U_A ..) from the contract module C."""
    s = C.MOTOR_STATE.idx
    return np.array([C.VOLTAGE.idx.u_alpha, C.VOLTAGE.idx.u_beta, C.LOAD_TORQUE.idx.T_L,
                     s.i_s_alpha, s.i_s_beta, s.phi_r_alpha, s.phi_r_beta, s.omega, s.theta,
                     s.torque_e, s.Rs, s.Rr], dtype=np.int64)


@njit('void(f8, f8[::1], i8[::1])', cache=True)
def select_resistances(t, pc, pix):
    """The coefficient row in force at t: changed Rs, Rr for start <= t < end (scenario
    parameter_change, ParameterChange.factors), else nominal."""
    pix[PI_SEL] = 1 if pc[PC_START] <= t < pc[PC_END] else 0


@njit('void(f8[::1], f8[::1], f8[::1], i8[::1], f8[:, ::1])', cache=True)
def motor_state(state_out, x, pc, pix, cv):
    """/motor/state values at t_k: the state, the torque k_T (phi_ra i_sb - phi_rb i_sa) of
    motor.torque_e, Rs and Rr over [t_k, t_k+1) (PlantStage.state_values calls it with the
    arrays it reads: numba's dispatch costs ~50 ns per array argument)."""
    sel = pix[PI_SEL]
    for j in range(6):
        state_out[pix[PI_STATE + j]] = x[j]
    state_out[pix[PI_STATE + 6]] = cv[sel, C_KT] * (x[2] * x[1] - x[3] * x[0])
    state_out[pix[PI_STATE + 7]] = pc[PC_RS + sel]
    state_out[pix[PI_STATE + 8]] = pc[PC_RR + sel]


@njit('void(f8[::1], f8[::1], f8[::1], i8[::1], f8[:, ::1], f8[::1], f8[::1], i8[::1])',
      cache=True)
def plant_state(state_out, x, pc, pix, cv, kb, df, di):
    """``PlantStage.jit_state``: :func:`motor_state` with the stage's jit_args."""
    motor_state(state_out, x, pc, pix, cv)


@njit('void(i8, f8, f8, f8, f8[::1], f8[::1], i8[::1], f8[:, ::1], f8[::1], f8[::1], i8[::1])',
      cache=True)
def plant_step(k, u_a, u_b, T_L, x, pc, pix, cv, kb, df, di):
    """From t_k to t_k+1 with voltage(k), load(k), Rs/Rr(t_k) and f_s(t_k) held (eq. 1-5),
    then the Rs/Rr row of t_k+1."""
    f_s1, f_s2 = dynamics_value(k * pc[PC_TS], df, di)
    rk4_steps(x, cv[pix[PI_SEL]], u_a, u_b, T_L, pc[PC_H], pix[PI_NSUB], f_s1, f_s2, kb)
    select_resistances((k + 1) * pc[PC_TS], pc, pix)


@njit('void(i8, f8[::1], f8[::1], f8[::1], f8[::1], i8[::1], f8[:, ::1], f8[::1], f8[::1], '
      'i8[::1])', cache=True)
def plant_advance(k, volt, load, x, pc, pix, cv, kb, df, di):
    """``PlantStage.jit_advance``: :func:`plant_step` on the /control/voltage and
    /ev/load_torque values arrays."""
    plant_step(k, volt[pix[PI_U_A]], volt[pix[PI_U_B]], load[pix[PI_T_L]], x, pc, pix, cv, kb,
               df, di)
