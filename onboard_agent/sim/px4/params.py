"""The PX4 parameters the simulated PX4 knows, with PX4's defaults and MAVLink types.

Values the simulator's behaviour reads (timeouts, flow gating, landing) come from this table,
so ``batmobility px4 params --apply`` changes them exactly as on a real vehicle. Integer
parameters travel bytewise in PARAM_SET/PARAM_VALUE's float field (PX4's convention).
"""

from __future__ import annotations

from onboard_agent.flight.params import PARAM_INT32, PARAM_REAL32

# name -> (default, MAV_PARAM_TYPE); defaults of PX4 main (reference 2.1, 4.4-4.7)
PX4_DEFAULTS: dict[str, tuple[float, int]] = {
    "COM_OF_LOSS_T": (1.0, PARAM_REAL32),
    "COM_OBL_RC_ACT": (0, PARAM_INT32),
    "COM_DISARM_LAND": (2.0, PARAM_REAL32),
    "COM_DISARM_PRFLT": (10.0, PARAM_REAL32),
    "COM_SPOOLUP_TIME": (1.0, PARAM_REAL32),
    "COM_ARM_WO_GPS": (1, PARAM_INT32),
    "COM_RC_IN_MODE": (3, PARAM_INT32),
    "NAV_RCL_ACT": (2, PARAM_INT32),
    "NAV_DLL_ACT": (0, PARAM_INT32),
    "MAV_FWDEXTSP": (1, PARAM_INT32),
    "MPC_LAND_SPEED": (0.7, PARAM_REAL32),
    "MPC_THR_MIN": (0.12, PARAM_REAL32),
    "MPC_TKO_RAMP_T": (3.0, PARAM_REAL32),
    "MPC_THR_HOVER": (0.5, PARAM_REAL32),
    "MPC_Z_VEL_P_ACC": (4.0, PARAM_REAL32),
    "MPC_XY_VEL_P_ACC": (1.8, PARAM_REAL32),
    "MPC_XY_VEL_I_ACC": (0.4, PARAM_REAL32),
    "MPC_XY_VEL_D_ACC": (0.2, PARAM_REAL32),
    "MPC_ACC_HOR": (3.0, PARAM_REAL32),
    "MC_ROLL_P": (4.0, PARAM_REAL32),
    "MPC_Z_VEL_I_ACC": (2.0, PARAM_REAL32),
    "LNDMC_Z_VEL_MAX": (0.25, PARAM_REAL32),
    "LNDMC_XY_VEL_MAX": (1.5, PARAM_REAL32),
    "MPC_XY_VEL_MAX": (12.0, PARAM_REAL32),
    "EKF2_ACC_NOISE": (0.35, PARAM_REAL32),
    "EKF2_GYR_NOISE": (0.015, PARAM_REAL32),
    "EKF2_ACC_B_NOISE": (0.003, PARAM_REAL32),
    "EKF2_GRAV_NOISE": (1.0, PARAM_REAL32),
    "EKF2_PREDICT_US": (10000, PARAM_INT32),
    "EKF2_MAG_DECL": (0.0, PARAM_REAL32),
    "EKF2_OF_CTRL": (1, PARAM_INT32),
    "EKF2_OF_QMIN": (1, PARAM_INT32),
    "EKF2_OF_QMIN_GND": (0, PARAM_INT32),
    "EKF2_OF_N_MIN": (0.15, PARAM_REAL32),
    "EKF2_OF_N_MAX": (0.5, PARAM_REAL32),
    "EKF2_OF_GATE": (3.0, PARAM_REAL32),
    "EKF2_OF_DELAY": (20.0, PARAM_REAL32),
    "EKF2_OF_GYR_SRC": (0, PARAM_INT32),
    "EKF2_GPS_CTRL": (7, PARAM_INT32),
    "EKF2_HGT_REF": (1, PARAM_INT32),
    "EKF2_RNG_CTRL": (1, PARAM_INT32),
    "EKF2_RNG_DELAY": (5.0, PARAM_REAL32),
    "EKF2_RNG_QLTY_T": (1.0, PARAM_REAL32),
    "EKF2_NOAID_TOUT": (5_000_000, PARAM_INT32),
    "EKF2_DELAY_MAX": (200.0, PARAM_REAL32),
    "EKF2_MIN_RNG": (0.01, PARAM_REAL32),
    "SYS_HAS_GPS": (1, PARAM_INT32),
    "SYS_HAS_NUM_OF": (0, PARAM_INT32),
    "SYS_HAS_NUM_DIST": (0, PARAM_INT32),
    "SENS_FLOW_ROT": (0, PARAM_INT32),
    "SENS_FLOW_MINHGT": (0.08, PARAM_REAL32),
    "SENS_FLOW_MAXHGT": (100.0, PARAM_REAL32),
    "SENS_FLOW_MAXR": (8.0, PARAM_REAL32),
    "SENS_FLOW_RATE": (70.0, PARAM_REAL32),
    "SENS_FLOW_SCALE": (1.0, PARAM_REAL32),
}
