"""The friction/rope modes of a crane and the process's caches of them.

:class:`ModeData` holds what one friction/rope mode needs whatever the segment (its modal
system, the output, event-function, integral and quantity rows), built from the
:class:`ModeInputs` the simulator gives it; the mode cache keeps them across the runs of a
process, the model cache each configuration's CraneModel.
"""
from __future__ import annotations

from collections import OrderedDict
from typing import NamedTuple

import numpy as np

from ..model.crane import CraneModel
from ..model.parameters import Config
from . import boundary
from .drive import DRIVE_PI, DriveLoop
from .events import SLACK_LOOSE, STUCK, EventFunction
from .modal import ModalSystem, ProgramTemplate
from .telemetry import output_rows, own_shaft_factors, twists_to_angles


class ModeInputs(NamedTuple):
    """What a mode is built from, as the simulator has it when the mode is first needed."""
    model: CraneModel
    system: tuple            # (ModalSystem of the kept states, A, c, kept states)
    elastic_length: float    # the rope's elastic length in its band (taut rope)
    output_rows: np.ndarray  # the telemetry's output rows y = O x (full state)
    friction_bodies: list    # the working brakes' bodies and the drum
    brake_bodies: frozenset  # the working brakes' bodies
    drive_event_rows: list   # the drive's event functions (kind, body, row 0, row 1)


# What one friction/rope mode of a crane needs (segment.ModeData: its eigendecomposition, the
# output, event and quantity rows) is the same in every run of that crane that stops at the
# same rope length: kept across runs in this process (a HIL rig resetting the same crane, a
# study repeating a scenario), the most recently used first, at most this many modes.
_MODE_CACHE: "OrderedDict" = OrderedDict()
_MODE_CACHE_SIZE = 256
# keys that do not enter the modes' matrices (run length, output rates, recording)
_NOT_IN_MODES = ("simulation.duration_s", "simulation.pre_stop_s", "simulation.sample_rate_hz",
                 "simulation.event_step_s", "publish_rate_hz", "status_rate_hz", "record",
                 "record_dir")


def clear_mode_cache() -> None:
    """Forget the modes (and crane models) kept across runs (benchmarks measure runs from
    nothing with it)."""
    _MODE_CACHE.clear()
    _MODEL_CACHE.clear()


# The CraneModel of a configuration (its matrices, girder eigenproblem, mode shapes) is the
# same in every run of that crane: built once per process, each simulator gets a shallow
# copy (what a simulator changes on its model, c_w at the stop and a brake after a fault,
# it rebinds on its copy; the shared arrays are read-only, so that nothing can write them).
_MODEL_CACHE: "OrderedDict" = OrderedDict()
_MODEL_CACHE_SIZE = 32


# the last configuration's cache key, while it is the same (frozen) Config and values map:
# sorting and hashing its ~90 values cost ~20 us a run, in a loop of runs of one crane
_LAST_KEY: list = [None, None, None]  # [config, config.values, key]


def _model_key(config: Config) -> tuple:
    last = _LAST_KEY
    if last[0] is config and last[1] is config.values:
        return last[2]
    key = tuple(sorted(config.values.items()))
    last[:] = (config, config.values, key)
    return key


class HashedKey:
    """A cache key's tuple with its hash computed once: a tuple does not keep its hash, and
    the crane's ~90 values were hashed again at every look-up of a mode (~7 us each)."""

    __slots__ = ("key", "_hash")

    def __init__(self, key: tuple):
        self.key = key
        self._hash = hash(key)

    def __hash__(self) -> int:
        return self._hash

    def __eq__(self, other) -> bool:
        return self is other or (isinstance(other, HashedKey) and self._hash == other._hash
                                 and self.key == other.key)

    def __reduce__(self):  # (a string's hash differs between processes: computed anew)
        return HashedKey, (self.key,)


def _shallow_copy(mdl: CraneModel) -> CraneModel:
    """copy.copy of a CraneModel (a plain class: its __dict__), without copy's protocol
    look-ups (~10 us a run)."""
    new = object.__new__(type(mdl))
    new.__dict__.update(mdl.__dict__)
    return new


def crane_model(config: Config) -> tuple[CraneModel, dict]:
    """The configuration's CraneModel (a shallow copy of the process's) and what the
    simulators derive from the crane alone, kept with it (filled by the first of them;
    shared: nothing may write it)."""
    key = _model_key(config)
    entry = _MODEL_CACHE.get(key)
    if entry is None:
        mdl = CraneModel(config)
        for value in vars(mdl).values():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
        # (the modes depend on the crane, not on how long or how finely a run is sampled)
        modes_key = HashedKey(tuple((k, v) for k, v in key if k not in _NOT_IN_MODES))
        entry = _MODEL_CACHE[key] = (mdl, {"modes_key": modes_key})
        if len(_MODEL_CACHE) > _MODEL_CACHE_SIZE:
            _MODEL_CACHE.popitem(last=False)
    else:
        _MODEL_CACHE.move_to_end(key)
    return _shallow_copy(entry[0]), entry[1]


def crane_parts(config: Config, mdl: CraneModel) -> dict:
    """What the simulators of a crane derive from it alone, kept with the crane model
    (crane_model's dict, filled once, all at once: no half-filled entry if one fails):
    the telemetry's output rows, angle and shaft factors (read-only), the drive loop."""
    parts = {"outputs": output_rows(mdl), "twist_to_angle": twists_to_angles(mdl),
             "own_shaft": own_shaft_factors(mdl), "drive": DriveLoop.from_config(config, mdl)}
    for part in (parts["outputs"][0], parts["own_shaft"]):  # (numpy only)
        part.setflags(write=False)
    return parts


def cached_mode(key, build):
    """The process-wide ModeData of ``key`` (crane, stop length, mode), built if missing."""
    data = _MODE_CACHE.get(key)
    if data is None:
        data = build()
        _MODE_CACHE[key] = data
        if len(_MODE_CACHE) > _MODE_CACHE_SIZE:
            _MODE_CACHE.popitem(last=False)
    else:
        _MODE_CACHE.move_to_end(key)
    return data


class ModeData:
    """What one mode needs that does not change from segment to segment (cached)."""

    def __init__(self, inputs: ModeInputs, key, active: tuple, ramping: tuple):
        mdl = inputs.model
        taut, stuck, drum_sign, bucket, slack_watch = key[:5]
        self.modal, A, self.c, self.keep = inputs.system
        keep = self.keep
        self.taut = taut
        self.T_row = mdl.tension_row(inputs.elastic_length) if taut else np.zeros(mdl.size)
        col = {int(i): n for n, i in enumerate(keep)}
        self.drum_free = mdl.drum not in stuck
        eye = np.eye(keep.size)
        # level-1 rows: drum angle, then the slipping brakes that have a capacity
        rows1 = [eye[col[mdl.w_index(mdl.drum)]]] if self.drum_free else []
        rows2 = []
        self.work_rows = []  # (brake index, level-1 row, level-2 row or -1)
        for ib, bk in enumerate(mdl.brakes):
            if bk.body not in active:
                continue
            unit = eye[col[mdl.w_index(bk.body)]]
            rows1.append(unit)
            r2 = -1
            if bk.body in ramping:
                rows2.append(unit)
                r2 = len(rows2) - 1
            self.work_rows.append((ib, len(rows1) - 1, r2))
        # (as the kernels take them: kernels.work_terms)
        self.work_row_array = np.array(self.work_rows, dtype=np.int64).reshape(-1, 3)
        self.stuck = stuck
        self._quantity_rows = None
        self._build_events(inputs, stuck, active, slack_watch)
        modal = self.modal
        # (the kernels take C-contiguous arrays: one specialisation, compiled at warm-up)
        self.W_state = np.ascontiguousarray(modal.V)
        # the outputs y = O x the telemetry needs, then the reported quantities' rows (the
        # extrema's grid values come out of the same product)
        self.n_out = inputs.output_rows.shape[0]
        self._quantity_rows = self._build_quantity_rows(mdl)
        U, _ = self._quantity_rows
        self.n_l1 = len(rows1)
        # all the modal rows in one product: outputs and quantities; event functions;
        # level-1 rows and the event functions' integral parts; level-2 rows
        parts = [inputs.output_rows[:, keep], U, self.R0,
                 np.array(rows1).reshape(-1, keep.size), self.R1,
                 np.array(rows2).reshape(-1, keep.size)]
        W = modal.rows(np.vstack(parts))
        ends = np.cumsum([len(p) for p in parts])
        self.W_out = W[:ends[1]]
        self.W_ev0 = W[ends[1]:ends[2]]
        self.W_l1 = W[ends[2]:ends[4]]
        self.W_ev1 = W[ends[3]:ends[4]]
        self.W_l2 = W[ends[4]:]
        self.W_l1_kept = np.ascontiguousarray(self.W_l1[:self.n_l1])  # (the level-1 outputs)
        self._templates = {}

    # order of the requests: outputs (the quantity rows after them), event functions,
    # level-1 rows, level-2 rows[, state]
    EVENTS = 1

    def template(self, with_state: bool) -> ProgramTemplate:
        tp = self._templates.get(with_state)
        if tp is None:
            requests = [(self.W_out, 0), [(self.W_ev0, 0), (self.W_ev1, 1)],
                        (self.W_l1[:self.n_l1], 1), (self.W_l2, 2)]
            if with_state:
                requests.append((self.W_state, 0))
            tp = self._templates[with_state] = ProgramTemplate(self.modal, requests)
        return tp

    def fused_constants(self) -> tuple:
        """kernels.run_segment's structure of this mode (boundary.ModeArrays' fields as a
        plain tuple; kept: the same for every segment)."""
        consts = self.__dict__.get("_fused")
        if consts is None:
            consts = self._fused = tuple(boundary.pack_mode(self, *self._quantity_rows))
        return consts

    def quantity_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The reported quantities as functionals of the kept states, U (F, kept), the rows
        of

            shaft torques (S), rope force, girder moment, brake torques (B),
            brake drum speeds (B, drum axis), drum speed, payload velocity

        (high-speed side where the telemetry is; a slipping brake's torque and the payload
        in free flight are polynomials, SegmentPlan._quantity_poly), and U A (for the time
        derivatives at the segment's ends)."""
        return self._quantity_rows

    def _build_quantity_rows(self, mdl) -> tuple[np.ndarray, np.ndarray]:
        keep = self.keep
        ig = mdl.i_g
        N = mdl.size
        rows = []
        for j in range(mdl.m - 1):
            r = np.zeros(N)
            r[mdl.iq.start + j] = mdl.k[j] / ig
            rows.append(r)
        rows.append(self.T_row.copy())
        r = np.zeros(N)
        r[mdl.ia] = mdl.moment_row
        rows.append(r)
        shaft = mdl.body_torque_rows(np.zeros(N))  # (the shafts' alone: no rope)
        for bk in mdl.brakes:  # stuck: the holding torque; slipping: a polynomial (bind)
            rows.append(-shaft[bk.body] / ig if bk.body in self.stuck and not bk.failed
                        else np.zeros(N))
        for bk in mdl.brakes:
            r = np.zeros(N)
            if bk.body not in self.stuck:
                r[mdl.w_index(bk.body)] = 1.0
            rows.append(r)
        r = np.zeros(N)
        if self.drum_free:
            r[mdl.w_index(mdl.drum)] = 1.0
        rows.append(r)
        r = np.zeros(N)
        if self.taut:
            r[mdl.ivq] = 1.0
        rows.append(r)
        U = np.ascontiguousarray(np.array(rows)[:, keep])
        return U, U @ self.modal.A

    def _build_events(self, inputs: ModeInputs, stuck, active, slack_watch) -> None:
        mdl, T_row, keep = inputs.model, self.T_row, self.keep
        rows0, rows1, funcs = [], [], []
        zero = np.zeros(mdl.size)

        def add(kind, body, r0, r1=None):
            funcs.append(EventFunction(kind, body, len(funcs)))
            rows0.append(r0)
            rows1.append(zero if r1 is None else r1)

        drum_w = np.zeros(mdl.size)
        if self.drum_free:
            drum_w[mdl.w_index(mdl.drum)] = 1.0
        torque_rows = mdl.body_torque_rows(T_row)
        for body in inputs.friction_bodies:
            if body in stuck:
                tq = torque_rows[body]
                if body in inputs.brake_bodies:  # capacity enters through the polynomial
                    add("break_loose", body, tq)
                    add("break_loose", body, -tq)
                else:  # J5 held by the resistance: capacity (1 - eta) r T
                    caprow = mdl.resistance_capacity_row(T_row)
                    add("break_loose", body, tq - caprow)
                    add("break_loose", body, -tq - caprow)
            elif body in active or body not in inputs.brake_bodies:
                w = np.zeros(mdl.size)
                w[mdl.w_index(body)] = 1.0  # times -sign(slip): crosses up when the speed reaches 0
                add("zero_speed", body, w)
        if self.taut:
            add("slack", -1, -T_row)
            if self.drum_free:
                add("refresh_shorter", -1, zero, drum_w)
                add("refresh_longer", -1, zero, -drum_w)
        else:
            # delta(tau) = d0 + N_d (a - a0) + r (theta5 - theta5_0) - (v0 tau - g tau^2 / 2)
            r0 = zero.copy()
            r0[mdl.ia] = mdl.N_d
            if slack_watch == SLACK_LOOSE:  # straightens: delta rises through zero
                add("taut_elongation", -1, r0, mdl.r * drum_w)
            else:  # stretched: loose where delta falls to zero, taut where the tension returns
                add("loose", -1, -r0, -mdl.r * drum_w)
                # k_w delta + c_w delta': the tension the rope would have
                r0 = zero.copy()
                r0[mdl.ia] = mdl.k_w * mdl.N_d
                r0[mdl.iad] = mdl.c_w * mdl.N_d
                r0[mdl.w_index(mdl.drum)] = mdl.c_w * mdl.r
                add("taut_tension", -1, r0, mdl.k_w * mdl.r * drum_w)
        for kind, body, r0, r1 in inputs.drive_event_rows:  # the drive's (drive.py)
            add(kind, body, r0, r1)
        self.funcs = funcs
        # the event functions by kind, for SegmentPlan._polynomials (no string tests per
        # segment): the brakes' break-loose rows (capacity in the polynomial), the zero-speed
        # rows (sign), and the rest in order
        self.capacity_rows = [(f.row, f.body) for f in funcs
                              if f.kind == "break_loose" and f.body in inputs.brake_bodies]
        self.speed_rows = [(f.row, f.body) for f in funcs if f.kind == "zero_speed"]
        self.other_funcs = [f for f in funcs if f.kind not in ("break_loose", "zero_speed")]
        self.R0 = np.ascontiguousarray(np.array(rows0).reshape(-1, mdl.size)[:, keep])
        self.R1 = np.array(rows1).reshape(-1, mdl.size)[:, keep]


def kept_states(mdl: CraneModel, taut: bool, stuck: frozenset, integrator: bool) -> np.ndarray:
    """The states a mode integrates: not a stuck body's speed, not the drive's integrator
    where it is constant (held, unused), not the rope's elongation and the hook's speed
    while the rope is slack (free flight, in closed form)."""
    drop = {mdl.w_index(j) for j in stuck}
    if not integrator:
        drop.add(mdl.iint)
    if not taut:
        drop |= {mdl.idelta, mdl.ivq}
    return np.array([i for i in range(mdl.size) if i not in drop])


class RunModes:
    """The modes of one braking (from where the motion leaves the analytic steady motion):
    the modal systems and ModeData by mode key, this run's, with the process's cache
    (cached_mode) behind them. ``crane_key``: what the modes depend on besides the key
    (the crane, the rope length at the stop and c_w from it)."""

    def __init__(self, crane_key: tuple):
        self.crane_key = HashedKey(crane_key)
        self.systems: dict = {}
        self.modes: dict = {}

    @staticmethod
    def key(mdl: CraneModel, state: dict, rope, drive, stopped: bool, theta5: float) -> tuple:
        """The mode key now: rope (taut, band, slack watch), the stuck bodies, the drum's
        direction, the drive's mode (``state``: the friction states by body)."""
        stuck = frozenset(b for b, s in state.items() if s == STUCK)
        drum = mdl.drum
        taut, bucket, slack_watch = rope.key()
        drum_sign = 0 if (state[drum] == STUCK or not taut) else state[drum]
        return (taut, stuck, drum_sign, bucket, slack_watch,
                drive.key(stopped, drum not in stuck, theta5))

    def system(self, key, mdl: CraneModel, rope, drive) -> tuple:
        """(ModalSystem of the kept states, A, c, kept states) of mode ``key``."""
        sys_ = self.systems.get(key)
        if sys_ is None:
            taut, stuck, drum_sign, bucket, _watch = key[:5]
            A, c = mdl.system(taut, stuck, drum_sign, rope.length(bucket))
            integrator = key[5][0] == DRIVE_PI  # the PI loop's state and rows (drive.py)
            if integrator:
                drive.loop.add_loop_rows(A)
            keep = kept_states(mdl, taut, stuck, integrator)
            sys_ = (ModalSystem(A[np.ix_(keep, keep)]), A, c, keep)
            self.systems[key] = sys_
        return sys_

    def data(self, key, active: tuple, ramping: tuple, mdl: CraneModel, rope, drive,
             output_rows: np.ndarray, brakes) -> ModeData:
        """The ModeData of mode ``key`` with the slipping brakes ``active`` that have a
        capacity (``ramping``: those whose capacity ramps): this run's, or the process's
        (cached_mode), or built (``brakes``: the run's brakes.Brakes)."""
        data = self.modes.get((key, active, ramping))
        if data is None:
            def build():
                inputs = ModeInputs(model=mdl, system=self.system(key, mdl, rope, drive),
                                    elastic_length=rope.length(key[3]),
                                    output_rows=output_rows,
                                    friction_bodies=list(brakes.friction_bodies),
                                    brake_bodies=frozenset(brakes.brake_of_body),
                                    drive_event_rows=drive.event_rows(key[5]))
                return ModeData(inputs, key, active, ramping)
            data = self.modes[(key, active, ramping)] = cached_mode(
                (self.crane_key, key, active, ramping), build)
        return data
