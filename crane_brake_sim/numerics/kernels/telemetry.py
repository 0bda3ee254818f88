"""Kernels of the telemetry: a block of samples' Telemetry fields from the model's values at
them (samples_into) and the resistance torque at J5 (resistance_into), written once and used
by both ways a block reaches the Telemetry arrays: segment.telemetry_into (a taut rope's
segment, from its evaluated outputs) and raw_block_into (every other block:
numerics/telemetry.py's raw blocks of the steady motion, of a slack rope's or a logged
state's segment, and of the state where the model ended). Each works on a whole block, with
the samples as columns of the arrays it reads: a call per sample would pass each array as
its seven fields, which costs more than a sample's work.""" 
from __future__ import annotations

import numpy as np

from .jit import compiled


@compiled
def resistance_into(out, row0, drum_stuck, sd, eta, r, T, Q, q0, W, w0, shaft_q, shaft_w):
    """The resistance torque at J5 (a friction element) at K samples into out[row0:row0 + K]:
    where the drum is stuck, what holds it, the shafts' torque on J5 (the twists
    Q[q0 + j, k] and speeds W[w0 + b, k] on the rows shaft_q, shaft_w) less the rope's
    r T[k]; else the losses against its slip direction sd, (1 - eta) r T[k]."""
    for k in range(T.size):
        if drum_stuck:
            shaft = 0.0
            for j in range(shaft_q.size):
                shaft += Q[q0 + j, k] * shaft_q[j]
            for j in range(shaft_w.size):
                shaft += W[w0 + j, k] * shaft_w[j]
            out[row0 + k] = -(shaft - r * T[k])
        else:
            out[row0 + k] = -sd * (1.0 - eta) * r * T[k]


@compiled
def samples_into(row0, times, phase_code, Q, q0, W, w0, theta5, T, hook, vq, moment, TB, tb0,
                 torque_scale, cap0, slope, t0, failed, stuck, codes, kk, consts, brake_bodies,
                 motor, own, twist, time_s, phase, shaft_torque_Nm, brake_torque_Nm,
                 brake_capacity_Nm, brake_angle_rad, brake_speed_rad_s, brake_state,
                 friction_power_W, rope_force_N, relative_rope_force, girder_moment_Nm,
                 motor_speed_rpm, hook_position_m, hook_velocity_m_s, rope_length_m,
                 body_angle_rad, body_speed_rad_s):
    """Rows row0 on of the Telemetry arrays (named as its fields; the friction work and the
    resistance torque are the callers') from K samples at ``times``: the twists
    Q[q0 + j, k] (S of them) and speeds W[w0 + b, k] (R), the drum angle, rope force T,
    hook position and speed, girder moment (each (K,)); the brakes' torques
    TB[tb0 + b, k] * torque_scale (drum axis), their capacities cap0 + slope (t - t0) and
    states (``codes``: open, slipping, stuck, failed; ``failed``, ``stuck`` per brake). The
    body angles come from the drum angle and the twists (q_s = theta_s - theta_s+1,
    ``twist`` (S, R)). kk (S,) the shafts' k / i_g; consts (i_g, m_Q g, rpm per rad/s on the
    motor shaft, the run's rope length, r); own (R,) each body's own-shaft factor."""
    ig, mqg, rpm, length, r = consts[0], consts[1], consts[2], consts[3], consts[4]
    nq, nw = twist.shape[0], twist.shape[1]
    theta = np.empty(nw)
    for k in range(times.size):
        i = row0 + k
        t = times[k]
        time_s[i] = t
        phase[i] = phase_code
        for j in range(kk.size):
            shaft_torque_Nm[i, j] = Q[q0 + j, k] * kk[j]
        for b in range(nw):
            theta[b] = theta5[k]
            for j in range(nq):
                tw = twist[j, b]
                if tw != 0.0:
                    theta[b] += Q[q0 + j, k] * tw
        for b in range(brake_bodies.size):
            body = brake_bodies[b]
            torque = TB[tb0 + b, k] * torque_scale  # (drum axis)
            c = cap0[b] + slope[b] * (t - t0)
            speed = W[w0 + body, k]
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
        rope_force_N[i] = T[k]
        relative_rope_force[i] = T[k] / mqg
        girder_moment_Nm[i] = moment[k]
        motor_speed_rpm[i] = W[w0 + motor, k] * rpm
        hook_position_m[i] = hook[k]
        hook_velocity_m_s[i] = vq[k]
        rope_length_m[i] = length - r * theta5[k]
        for b in range(own.size):
            body_angle_rad[i, b] = theta[b] * own[b]
            body_speed_rad_s[i, b] = W[w0 + b, k] * own[b]


@compiled
def raw_block_into(times, Q, W, vq, moment, theta5, hook, T, resist, TB, torque_scale,
                   cap0, slope, t0, failed, stuck, work, phase_code, row0, codes, twist, kk,
                   consts, brake_bodies, motor, own, time_s, phase, shaft_torque_Nm,
                   brake_torque_Nm, brake_capacity_Nm, brake_angle_rad, brake_speed_rad_s,
                   brake_state, friction_power_W, friction_work_J, rope_force_N,
                   relative_rope_force, girder_moment_Nm, motor_speed_rpm, hook_position_m,
                   hook_velocity_m_s, rope_length_m, resistance_torque_Nm, body_angle_rad,
                   body_speed_rad_s):
    """A raw block's K samples (numerics/telemetry.py's RawBlock: per sample the times (K,),
    twists Q (S, K), speeds W (R, K), hook speed, girder moment, drum angle, hook position,
    rope force, resistance torque, brake torques TB (B, K) times torque_scale, friction work
    (K, B); per block the brakes' capacities cap0 + slope (t - t0), which are failed and
    stuck, the phase) into the Telemetry arrays from row row0 on (samples_into)."""
    samples_into(row0, times, phase_code, Q, 0, W, 0, theta5, T, hook, vq, moment, TB, 0,
                 torque_scale, cap0, slope, t0, failed, stuck, codes, kk, consts, brake_bodies,
                 motor, own, twist, time_s, phase, shaft_torque_Nm, brake_torque_Nm,
                 brake_capacity_Nm, brake_angle_rad, brake_speed_rad_s, brake_state,
                 friction_power_W, rope_force_N, relative_rope_force, girder_moment_Nm,
                 motor_speed_rpm, hook_position_m, hook_velocity_m_s, rope_length_m,
                 body_angle_rad, body_speed_rad_s)
    for k in range(times.size):
        resistance_torque_Nm[row0 + k] = resist[k]
        for b in range(work.shape[1]):
            friction_work_J[row0 + k, b] = work[k, b]
