"""Kernels of the telemetry: one sample's Telemetry fields from the model's values at it
(write_sample) and the resistance torque at J5 (resistance_torque), written once and used by
both ways a block of samples reaches the Telemetry arrays: segment.telemetry_into (a taut
rope's segment, from its evaluated outputs) and raw_block_into (every other block:
numerics/telemetry.py's raw blocks of the steady motion, of a slack rope's or a logged
state's segment, and of the state where the model ended)."""
from __future__ import annotations

import numpy as np

from .jit import compiled


@compiled
def resistance_torque(drum_stuck, sd, eta, r, T, q, w, shaft_q, shaft_w):
    """The resistance torque at J5 (a friction element): where the drum is stuck, what holds
    it, the shafts' torque on J5 (twists q, speeds w: the rows shaft_q, shaft_w) less the
    rope's r T; else the losses against its slip direction sd, (1 - eta) r T."""
    if drum_stuck:
        shaft = 0.0
        for j in range(q.size):
            shaft += q[j] * shaft_q[j]
        for j in range(w.size):
            shaft += w[j] * shaft_w[j]
        return -(shaft - r * T)
    return -sd * (1.0 - eta) * r * T


@compiled
def resistance_torques(drum_stuck, sd, eta, r, T, q, w, shaft_q, shaft_w):
    """resistance_torque at each of K samples (T (K,), q (K, S), w (K, R))."""
    out = np.empty(T.size)
    for k in range(T.size):
        out[k] = resistance_torque(drum_stuck, sd, eta, r, T[k], q[k], w[k], shaft_q, shaft_w)
    return out


@compiled
def write_sample(i, t, phase_code, q, w, theta5, T, resist, hook, vq, moment, torque_hs,
                 torque_scale, cap0, slope, t0, failed, stuck, codes, kk, consts, brake_bodies,
                 motor, own, twist, theta, time_s, phase, shaft_torque_Nm, brake_torque_Nm,
                 brake_capacity_Nm, brake_angle_rad, brake_speed_rad_s, brake_state,
                 friction_power_W, rope_force_N, relative_rope_force, girder_moment_Nm,
                 motor_speed_rpm, hook_position_m, hook_velocity_m_s, rope_length_m,
                 resistance_torque_Nm, body_angle_rad, body_speed_rad_s):
    """Row i of the Telemetry arrays (named as its fields; the friction work is the
    caller's) from one sample at time t: the twists q (S,) and speeds w (R,), the drum angle,
    rope force T, resistance torque, hook position and speed, girder moment; the brakes'
    torques torque_hs * torque_scale (drum axis), their capacities cap0 + slope (t - t0)
    and states (``codes``: open, slipping, stuck, failed; ``failed``, ``stuck`` per brake).
    The body angles come from the drum angle and the twists (q_s = theta_s - theta_s+1,
    ``twist``; ``theta`` (R,) is scratch). kk (S,) the shafts' k / i_g; consts (i_g, m_Q g,
    rpm per rad/s on the motor shaft, the run's rope length, r); own (R,) each body's
    own-shaft factor."""
    ig, mqg, rpm, length, r = consts[0], consts[1], consts[2], consts[3], consts[4]
    nq, nw = q.size, w.size
    time_s[i] = t
    phase[i] = phase_code
    for j in range(kk.size):
        shaft_torque_Nm[i, j] = q[j] * kk[j]
    for b in range(nw):
        theta[b] = theta5
        for j in range(nq):
            tw = twist[j, b]
            if tw != 0.0:
                theta[b] += q[j] * tw
    for b in range(brake_bodies.size):
        body = brake_bodies[b]
        torque = torque_hs[b] * torque_scale  # (drum axis)
        c = cap0[b] + slope[b] * (t - t0)
        speed = w[body]
        brake_torque_Nm[i, b] = torque / ig
        brake_capacity_Nm[i, b] = c / ig
        brake_angle_rad[i, b] = theta[body] * ig
        brake_speed_rad_s[i, b] = speed * ig
        if failed[b]:
            brake_state[i, b] = codes[3]
        elif stuck[b]:
            brake_state[i, b] = codes[2]
        else:
            brake_state[i, b] = codes[1] if c > 0.0 else codes[0]
        friction_power_W[i, b] = abs(torque * speed)
    resistance_torque_Nm[i] = resist
    rope_force_N[i] = T
    relative_rope_force[i] = T / mqg
    girder_moment_Nm[i] = moment
    motor_speed_rpm[i] = w[motor] * rpm
    hook_position_m[i] = hook
    hook_velocity_m_s[i] = vq
    rope_length_m[i] = length - r * theta5
    for b in range(own.size):
        body_angle_rad[i, b] = theta[b] * own[b]
        body_speed_rad_s[i, b] = w[b] * own[b]


@compiled
def raw_block_into(times, q, w, vq, moment, theta5, hook, T, resist, torque_hs, torque_scale,
                   cap0, slope, t0, failed, stuck, work, phase_code, row0, codes, twist, kk,
                   consts, brake_bodies, motor, own, time_s, phase, shaft_torque_Nm,
                   brake_torque_Nm, brake_capacity_Nm, brake_angle_rad, brake_speed_rad_s,
                   brake_state, friction_power_W, friction_work_J, rope_force_N,
                   relative_rope_force, girder_moment_Nm, motor_speed_rpm, hook_position_m,
                   hook_velocity_m_s, rope_length_m, resistance_torque_Nm, body_angle_rad,
                   body_speed_rad_s):
    """A raw block's K samples (numerics/telemetry.py's RawBlock: per sample the times (K,),
    twists (K, S), speeds (K, R), hook speed, girder moment, drum angle, hook position, rope
    force, resistance torque, brake torques (K, B) times torque_scale, friction work (K, B);
    per block the brakes' capacities cap0 + slope (t - t0), which are failed and stuck, the
    phase) written by write_sample into the Telemetry arrays from row row0 on."""
    theta = np.empty(w.shape[1])
    for k in range(times.size):
        i = row0 + k
        write_sample(i, times[k], phase_code, q[k], w[k], theta5[k], T[k], resist[k], hook[k],
                     vq[k], moment[k], torque_hs[k], torque_scale, cap0, slope, t0, failed,
                     stuck, codes, kk, consts, brake_bodies, motor, own, twist, theta, time_s,
                     phase, shaft_torque_Nm, brake_torque_Nm, brake_capacity_Nm,
                     brake_angle_rad, brake_speed_rad_s, brake_state, friction_power_W,
                     rope_force_N, relative_rope_force, girder_moment_Nm, motor_speed_rpm,
                     hook_position_m, hook_velocity_m_s, rope_length_m, resistance_torque_Nm,
                     body_angle_rad, body_speed_rad_s)
        for b in range(work.shape[1]):
            friction_work_J[i, b] = work[k, b]
