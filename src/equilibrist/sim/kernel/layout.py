"""The layout of the compiled core's arrays: option vectors, parameter columns, outcome
codes and the rows of a worker's scratch arrays (plain constants; numba freezes them
into the compiled code).

The scratch array ``L`` of a worker is flat, ``L[row * LANES + lane]``, so that every row
offset (``O_*``) is a compile-time constant and LLVM sees that rows do not overlap (it
then vectorizes across lanes).  The RK4 worker uses rows ``L_*``; the Tsit5 worker
shares them and adds rows ``A_*`` after them.
"""

from __future__ import annotations

from ..results import RECORD_COLUMNS, Outcome

# Column order of the per-trajectory parameter matrix: equilibrist.params.PARAM_FIELDS.
P_L, P_A, P_JU, P_JM, P_R, P_M, P_C1, P_J, P_M0, P_U0, P_C2, P_J0, P_GAMMA, P_MF, P_G = range(15)

# Outcome codes, from the one public definition (compile-time constants here).
TIMEOUT = int(Outcome.TIMEOUT)
CONVERGED = int(Outcome.CONVERGED)
FALLEN = int(Outcome.FALLEN)
FLOOR = int(Outcome.FLOOR)
ROLLED_OFF = int(Outcome.ROLLED_OFF)
LIFT = int(Outcome.LIFT)
SLIP = int(Outcome.SLIP)
DIVERGED = int(Outcome.DIVERGED)

# How the voltage is made.
MODE_CONTINUOUS, MODE_SAMPLED, MODE_HELD = range(3)

# Float options vector.
(
    F_DT,
    F_CONV_TOL,
    F_CONV_TOL_PHI_DOT,
    F_FALL_ANGLE,
    F_HALF_LENGTH,
    F_MU_BOARD,
    F_MU_FLOOR,
    F_DIVERGE,
    F_QUANT,
    F_HOLD,
    F_RTOL,
    F_ATOL,
    F_HOLD_TIME,
) = range(13)
N_FOPT = 13

# Integer options vector.
I_MODE, I_N_END, I_PAUSE_AT, I_CTRL_EVERY, I_DELAY, I_SAVE_EVERY, I_N_SAVE = range(7)
N_IOPT = 7

# Columns of the recorded trajectories.
N_REC = len(RECORD_COLUMNS)

#: Trajectories advanced together by one worker (see the module docstring).
LANES = 32

# Rows of a worker's float scratch array, shape (N_ROWS, LANES): per-lane coefficients,
# state, voltage, stage values, RK4 sums, convergence bookkeeping.
(
    L_B,
    L_C,
    L_D,
    L_E,
    L_K,
    L_GR,
    L_C1,
    L_C2,
    L_S1,
    L_S2,
    L_IPP,
    L_AAP,
    L_R,
    L_U0,
    L_G,
    L_M0,
    L_MM,
    L_ZC,
    L_K1,
    L_K2,
    L_K3,
    L_K4,
    L_K5,
    L_V0,
    L_X0,
    L_X1,
    L_X2,
    L_X3,
    L_X4,
    L_X5,
    L_U,
    L_SA,
    L_CA,
    L_Y0,
    L_Y1,
    L_Y3,
    L_Y4,
    L_Y5,
    L_S0X,
    L_S1X,
    L_S2X,
    L_S3X,
    L_S4X,
    L_S5X,
    L_NB,
    L_TB,
    L_NF,
    L_TF,
    L_CODE,
    L_T,
    L_INSIDE,
    L_TENTER,
) = range(52)
N_ROWS = 52
# L is flat, L[row * LANES + lane], so that every row offset is a compile-time constant
# and LLVM sees that rows do not overlap (it then vectorizes across lanes).
O_B = L_B * LANES
O_C = L_C * LANES
O_D = L_D * LANES
O_E = L_E * LANES
O_K = L_K * LANES
O_GR = L_GR * LANES
O_C1 = L_C1 * LANES
O_C2 = L_C2 * LANES
O_S1 = L_S1 * LANES
O_S2 = L_S2 * LANES
O_IPP = L_IPP * LANES
O_AAP = L_AAP * LANES
O_R = L_R * LANES
O_U0 = L_U0 * LANES
O_G = L_G * LANES
O_M0 = L_M0 * LANES
O_MM = L_MM * LANES
O_ZC = L_ZC * LANES
O_K1 = L_K1 * LANES
O_K2 = L_K2 * LANES
O_K3 = L_K3 * LANES
O_K4 = L_K4 * LANES
O_K5 = L_K5 * LANES
O_V0 = L_V0 * LANES
O_X0 = L_X0 * LANES
O_X1 = L_X1 * LANES
O_X2 = L_X2 * LANES
O_X3 = L_X3 * LANES
O_X4 = L_X4 * LANES
O_X5 = L_X5 * LANES
O_U = L_U * LANES
O_SA = L_SA * LANES
O_CA = L_CA * LANES
O_Y0 = L_Y0 * LANES
O_Y1 = L_Y1 * LANES
O_Y3 = L_Y3 * LANES
O_Y4 = L_Y4 * LANES
O_Y5 = L_Y5 * LANES
O_S0X = L_S0X * LANES
O_S1X = L_S1X * LANES
O_S2X = L_S2X * LANES
O_S3X = L_S3X * LANES
O_S4X = L_S4X * LANES
O_S5X = L_S5X * LANES
O_NB = L_NB * LANES
O_TB = L_TB * LANES
O_NF = L_NF * LANES
O_TF = L_TF * LANES
O_CODE = L_CODE * LANES
O_T = L_T * LANES
O_INSIDE = L_INSIDE * LANES
O_TENTER = L_TENTER * LANES

# Rows of a worker's integer scratch array (scalar bookkeeping only).
J_TRAJ, J_STEP, J_CTRL, J_NSAMP, J_SAVE, J_JSAVE = range(6)
N_JROWS = 6

# Rows of the adaptive worker's scratch array, after the RK4 rows (whose coefficient,
# state, voltage, stage-argument, force and bookkeeping rows it shares): the step, the
# proposal, log of the previous error, the error, the time of the next boundary, whether
# the step reaches it, the checks at the new state, the new state, and the 7 stages.
(
    A_H,
    A_HP,
    A_LEP,
    A_ERR,
    A_TSEG,
    A_REACH,
    A_INB1,
    A_CODE1,
    A_U1,
    A_NB1,
    A_TB1,
    A_NF1,
    A_TF1,
    A_Z0,
    A_Z1,
    A_Z2,
    A_Z3,
    A_Z4,
    A_Z5,
    A_FAC,
    A_LE,
    A_SPECIAL,
    A_TREC,
    A_NACC,
    A_NREJ,
    A_BKIND,
    A_FASTB,
) = range(N_ROWS, N_ROWS + 27)
A_KS1 = N_ROWS + 27  # stage j, component c: row A_KS1 + 6 (j - 1) + c
N_AROWS = A_KS1 + 42
O_H = A_H * LANES
O_HP = A_HP * LANES
O_LEP = A_LEP * LANES
O_ERR = A_ERR * LANES
O_TSEG = A_TSEG * LANES
O_REACH = A_REACH * LANES
O_INB1 = A_INB1 * LANES
O_CODE1 = A_CODE1 * LANES
O_U1 = A_U1 * LANES
O_NB1 = A_NB1 * LANES
O_TB1 = A_TB1 * LANES
O_NF1 = A_NF1 * LANES
O_TF1 = A_TF1 * LANES
O_Z0 = A_Z0 * LANES
O_FAC = A_FAC * LANES
O_LE = A_LE * LANES
O_SPECIAL = A_SPECIAL * LANES
O_TREC = A_TREC * LANES
O_NACC = A_NACC * LANES
O_NREJ = A_NREJ * LANES
O_BKIND = A_BKIND * LANES
O_FASTB = A_FASTB * LANES
O_KS1 = A_KS1 * LANES
O_KS2 = O_KS1 + 6 * LANES
O_KS3 = O_KS2 + 6 * LANES
O_KS4 = O_KS3 + 6 * LANES
O_KS5 = O_KS4 + 6 * LANES
O_KS6 = O_KS5 + 6 * LANES
O_KS7 = O_KS6 + 6 * LANES
# offsets of the state components 0..5 within a block of 6 rows
C0, C1_, C2_, C3_, C4_, C5_ = (0, LANES, 2 * LANES, 3 * LANES, 4 * LANES, 5 * LANES)

# Integer row of the adaptive worker, after the RK4 ones: the grid index of the next
# boundary.
J_BOUND = N_JROWS
N_JROWS_A = N_JROWS + 1
