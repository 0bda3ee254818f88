"""Typed, validated configuration of the crane, its brakes and the scenario.

One flat key space serves the YAML files, the CLI's ``--set`` and the node's ROS
parameters: nested YAML mappings flatten to dotted keys (``brakes.brake4.capacity_Nm``).
Every key has a schema entry with its type, unit, allowed range and whether a running
node can apply it at once or only at the next reset. Loading fails with
:class:`ConfigError`, whose message names the key, the value and what is allowed.

All values are SI; the unit is part of the key name.
"""
from __future__ import annotations

import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml

from .actions import SpeedCommand
from .faults import parse_faults
# the schema's building blocks (model/fields.py) are part of this module's API
from .fields import (BODY_NAMES, BRAKE_BODIES, BRAKE_FIELDS, ConfigError, Field,  # noqa: F401
                     float_field as _f)


def _encoder_fields(name: str, what: str, *, counts: int, window_s: float) -> list[Field]:
    """``sensors.<name>.*`` of an encoder (crane_brake_sim.sensors.encoder)."""
    p = f"sensors.{name}."
    return [Field(p + "counts_per_rev", int, f"{what} counts per revolution (0: ideal)", 0,
                  1000000, required=False, default=counts),
            _f(p + "speed_window_s", f"{what} speed window, s (0: true speed)", 0, 1,
               required=False, default=window_s),
            _f(p + "delay_s", f"{what} transport delay, s", 0, 1, required=False, default=0.0)]


def _chain_fields(name: str, what: str, unit: str, hi: float, *, resolution: float,
                  noise: float, lag_s: float) -> list[Field]:
    """``sensors.<name>.*`` of a measurement chain (crane_brake_sim.sensors.conditioning)."""
    p = f"sensors.{name}."
    return [_f(p + f"resolution_{unit}", f"{what} resolution, {unit} (0: none)", 0, hi,
               required=False, default=resolution),
            _f(p + f"noise_{unit}", f"{what} noise, standard deviation, {unit}", 0, hi,
               required=False, default=noise),
            _f(p + "lag_s", f"{what} first-order time constant, s", 0, 10, required=False,
               default=lag_s),
            _f(p + "delay_s", f"{what} transport delay, s", 0, 1, required=False, default=0.0)]


# Schema of the fixed keys. Brake keys are generated per brake name (BRAKE_FIELDS).
SCHEMA: dict[str, Field] = {f.key: f for f in [
    # operating point (the node's main parameters)
    _f("motor_speed_rpm", "signed motor speed before the stop, + hoisting, rpm", -3000, 3000),
    _f("payload_mass_kg", "payload incl. load-handling device, kg", 1.0, 500000),
    _f("trolley_position_m", "trolley wheel axis O3 position y_o3 along the span, m", 0, 1000),
    _f("rope_length_m", "initial free length l0 of the hanging rope, m", 0.05, 1000, gt=True),
    Field("girder_modes", int, "number n of sine modes per girder", 1, 40),
    # node
    _f("publish_rate_hz", "telemetry publish rate of the node, Hz", 1, 5000),
    _f("status_rate_hz", "status (diagnostics) publish rate of the node, Hz", 0.1, 100, live=True),
    Field("record_dir", str, "directory for the node's MCAP runs", live=False),
    Field("record", bool, "record every run to MCAP"),
    _f("record_max_size_mb", "split a run's recording into files of at most this size "
       "(rosbag2-style; 0 = no limit), MB", 0, 1e6, required=False, default=0.0),
    _f("record_max_duration_s", "split a run's recording into files of at most this much "
       "simulated time (0 = no limit), s", 0, 1e7, required=False, default=0.0),
    # sensors (crane_brake_sim.sensors): 0 = ideal
    Field("sensors.seed", int, "seed of the sensors' noise", 0, 2 ** 31 - 1, required=False,
          default=1),
    *_encoder_fields("motor_encoder", "motor encoder (J2)", counts=2048, window_s=0.01),
    *_encoder_fields("drum_encoder", "drum encoder (J5)", counts=8192, window_s=0.02),
    *_chain_fields("load_cell", "load cell", "N", 1e6, resolution=10.0, noise=100.0,
                   lag_s=0.008),
    *_chain_fields("hook_position", "hook position", "m", 1, resolution=0.001, noise=0.0,
                   lag_s=0.0),
    # stop category (IEC 60204-1, 9.2.2) and the hoist drive (not in the paper; docs/model.md,
    # section 7)
    Field("stop_category", int, "stop category of every stop (emergency stop and limit switch): "
          "0 = power removed at once, brakes drop (the paper); 1 = the drive decelerates, the "
          "brakes drop at drive.brake_speed_rpm, then power is removed; 2 = the drive "
          "decelerates to zero and keeps holding, brakes stay released", 0, 2,
          required=False, default=0),
    _f("drive.speed_loop_bandwidth_rad_s", "natural frequency of the PI speed loop on the rigid "
       "mechanism (Kp = 2 zeta w J, Ki = w^2 J, J: all inertias and the payload on the drum "
       "axis), rad/s", 0, 1000, gt=True, required=False, default=20.0),
    _f("drive.speed_loop_damping", "damping ratio zeta of the PI speed loop on the rigid "
       "mechanism", 0, 10, gt=True, required=False, default=1.0),
    _f("drive.torque_limit_Nm", "drive torque limit on the motor shaft (either direction), N m",
       0, 1e7, gt=True, required=False, default=1200.0),
    _f("drive.accel_rpm_per_s", "ramp of the speed reference while its magnitude rises, rpm/s",
       0, 1e6, gt=True, required=False, default=712.0),
    _f("drive.decel_rpm_per_s", "ramp of the speed reference while its magnitude falls (also "
       "the controlled stop's deceleration), rpm/s", 0, 1e6, gt=True, required=False,
       default=712.0),
    _f("drive.torque_ramp_down_s", "category 1: once the brakes are set, the drive ramps its "
       "torque to zero in this time, then removes power (0: at once), s", 0, 10,
       required=False, default=0.2),
    _f("drive.brake_speed_rpm", "category 1 stop: the brakes drop when |motor speed| falls to "
       "this, rpm", 0, 3000, required=False, default=20.0),
    _f("drive.takeover_torque_limit_Nm", "brake-failure takeover (DriveTakeover after a stop): "
       "the drive's torque limit on the motor shaft while it holds or creeps the load, N m",
       0, 1e7, gt=True, required=False, default=1200.0),
    _f("drive.creep_speed_rpm", "brake-failure takeover: the largest |speed command| the "
       "drive takes while it has taken over (a larger one is refused), motor rpm", 0, 3000,
       gt=True, required=False, default=70.0),
    # numerics
    _f("simulation.duration_s", "simulated time after the emergency stop (batch), s", 0, 3600, gt=True),
    _f("simulation.pre_stop_s", "steady motion simulated before the stop (batch), s", 0, 3600),
    _f("simulation.sample_rate_hz", "output sample rate (batch), Hz", 1, 1e6),
    _f("simulation.event_step_s", "largest spacing of the event-detection grid, s", 1e-6, 1e-2),
    _f("simulation.rope_length_tolerance",
       "relative change of the rope's elastic length l + 2 l_d before the rope stiffness is "
       "refreshed (the stiffness used stays within half of it)", 1e-7, 0.5),
    # crane: girders
    _f("crane.girder.span_m", "span L, m", 0, 1000, gt=True),
    _f("crane.girder.mass_kg", "mass m_g of ONE girder, kg", 0, 1e7, gt=True),
    _f("crane.girder.second_moment_m4", "second moment of area I_x of one girder, m^4", 0, 100, gt=True),
    _f("crane.girder.youngs_modulus_Pa", "Young's modulus E, Pa", 0, 1e16, gt=True),
    _f("crane.girder.damping_ratio", "damping ratio xi_g of the first girder mode", 0, 1),
    # crane: trolley
    _f("crane.trolley.mass_kg", "trolley mass m_T, kg", 0, 1e7),
    _f("crane.trolley.pitch_inertia_kgm2", "trolley pitch inertia J_T, kg m^2", 0, 1e9),
    _f("crane.trolley.wheelbase_m", "trolley wheelbase b, m", 0, 100, gt=True),
    _f("crane.trolley.cog_offset_m", "chi_T: trolley centre of mass from axis O3, m", 0, 100),
    _f("crane.trolley.drum_offset_m", "chi_d: rope drum axis from axis O3, m", 0, 100),
    # crane: drivetrain (drum-referred)
    *[_f(f"crane.drivetrain.inertia_kgm2.J{i}", f"inertia J{i}, drum-referred, kg m^2", 0, 1e8, gt=True,
         required=(i not in (1, 6))) for i in range(1, 7)],
    *[_f(f"crane.drivetrain.stiffness_Nm_per_rad.k{i}",
         f"torsional stiffness k{i} between J{i} and J{i+1}, drum-referred, N m/rad", 0, 1e14, gt=True,
         required=(i not in (1, 5))) for i in range(1, 6)],
    _f("crane.drivetrain.damping_coefficient_s", "c_s: shaft damping = c_s K_L, s", 0, 1),
    _f("crane.drivetrain.gear_ratio", "i_g: drum-referred / high-speed-shaft quantity ratio", 0, 1e4, gt=True),
    _f("crane.drivetrain.efficiency", "mechanism efficiency eta_L", 0, 1, gt=True),
    _f("crane.drivetrain.rated_speed_rpm", "rated motor speed n_e, rpm", 0, 1e5, gt=True),
    # crane: rope
    _f("crane.rope.axial_stiffness_N", "k_w: total rope force per unit strain of all falls, N", 0, 1e13, gt=True),
    _f("crane.rope.damping_ratio", "damping ratio xi_w of the payload on the rope", 0, 1),
    _f("crane.rope.drum_radius_m", "R_d: rope wrapping radius on the drum, m", 0, 10, gt=True),
    Field("crane.rope.reeving", int, "m_s: reeving of the pulley block", 1, 64),
    _f("crane.rope.groove_friction", "mu: rope/drum-groove friction coefficient", 0, 2, gt=True),
    _f("crane.rope.upper_limit_rope_length_m", "rope length at the upper limit switch, m", 0, 1000),
    _f("crane.rope.lower_limit_rope_length_m", "rope length at the lower limit switch, m", 0, 1000, gt=True),
    _f("gravity_m_s2", "gravitational acceleration, m/s^2", 0, 100, gt=True),
    # outcomes of a run (crane_brake_sim.numerics.outcomes; docs/model.md, section 11):
    # the limits beyond which a run is a runaway, load_dropped or overload
    _f("safety.overspeed_factor", "runaway: drum speed beyond this times the rated speed n_e",
       1, 100, gt=True, required=False, default=1.5),
    _f("safety.max_rope_length_m", "load_dropped: rope length at which the rope is fully paid "
       "out (drum capacity), m", 0, 1e4, gt=True, required=False, default=45.0),
    _f("safety.ground_rope_length_m", "load_dropped: rope length at which the load reaches the "
       "ground, m (0: no ground above the rope's end)", 0, 1e4, required=False, default=0.0),
    _f("safety.design_limits.shaft_torque_Nm", "overload: design limit of every shaft torque, "
       "high-speed side, N m", 0, 1e9, gt=True, required=False, default=1500.0),
    _f("safety.design_limits.rope_force_N", "overload: design limit of the rope force, N", 0,
       1e10, gt=True, required=False, default=6.4e5),
]}

_BRAKE_KEY = re.compile(r"^brakes\.([A-Za-z][A-Za-z0-9_]*)\.([A-Za-z_]+)$")


def brake_setting(key: str) -> tuple[str, str] | None:
    """(brake name, setting) of a ``brakes.<name>.<setting>`` key, else None."""
    m = _BRAKE_KEY.match(key)
    return (m.group(1), m.group(2)) if m else None


def field_for(key: str) -> Field:
    """Schema entry for a flat key (brake keys included); ConfigError if unknown."""
    if key in SCHEMA:
        return SCHEMA[key]
    m = _BRAKE_KEY.match(key)
    if m and m.group(2) in BRAKE_FIELDS:
        f = BRAKE_FIELDS[m.group(2)]
        return Field(key, f.kind, f"brake {m.group(1)}: {f.description}", f.minimum, f.maximum,
                     f.choices, f.required, f.default, f.live, f.exclusive_minimum)
    if m:
        raise ConfigError(f"{key}: unknown brake setting {m.group(2)!r}; allowed: "
                          + ", ".join(BRAKE_FIELDS))
    close = [k for k in SCHEMA if k.split(".")[-1] == key.split(".")[-1]]
    hint = f" (did you mean {close[0]}?)" if close else ""
    raise ConfigError(f"{key}: unknown parameter{hint}")


def coerce_values(values: Mapping[str, Any]) -> dict[str, Any]:
    """{flat key: value} -> the same keys with values of their schema types (ConfigError)."""
    return {key: field_for(key).coerce(value) for key, value in values.items()}


# --------------------------------------------------------------------------- typed objects

@dataclass(frozen=True)
class Girder:
    span_m: float
    mass_kg: float
    second_moment_m4: float
    youngs_modulus_Pa: float
    damping_ratio: float


@dataclass(frozen=True)
class Trolley:
    mass_kg: float
    pitch_inertia_kgm2: float
    wheelbase_m: float
    cog_offset_m: float
    drum_offset_m: float


@dataclass(frozen=True)
class Drivetrain:
    inertia_kgm2: Mapping[str, float]  # "J1".."J6" present where configured
    stiffness_Nm_per_rad: Mapping[str, float]  # "k1".."k5"
    damping_coefficient_s: float
    gear_ratio: float
    efficiency: float
    rated_speed_rpm: float


@dataclass(frozen=True)
class Rope:
    axial_stiffness_N: float
    damping_ratio: float
    drum_radius_m: float
    reeving: int
    groove_friction: float
    upper_limit_rope_length_m: float
    lower_limit_rope_length_m: float


@dataclass(frozen=True)
class Brake:
    name: str
    body: str
    capacity_Nm: float  # high-speed side
    delay_s: float
    ramp_s: float
    failed: bool
    capacity_factor: float

    @property
    def effective_capacity_Nm(self) -> float:
        """High-speed-side capacity after failure and weakening."""
        return 0.0 if self.failed else self.capacity_Nm * self.capacity_factor


@dataclass(frozen=True)
class Simulation:
    duration_s: float
    pre_stop_s: float
    sample_rate_hz: float
    event_step_s: float
    rope_length_tolerance: float


@dataclass(frozen=True)
class Safety:
    """The limits of the run's outcomes (``safety.*``; defaults in SCHEMA)."""
    overspeed_factor: float = 1.5
    max_rope_length_m: float = 45.0
    ground_rope_length_m: float = 0.0
    shaft_torque_limit_Nm: float = 1500.0
    rope_force_limit_N: float = 6.4e5


@dataclass(frozen=True)
class Config:
    """The whole validated configuration; ``values`` keeps the flat key -> value map."""

    motor_speed_rpm: float
    payload_mass_kg: float
    trolley_position_m: float
    rope_length_m: float
    girder_modes: int
    publish_rate_hz: float
    status_rate_hz: float
    record_dir: str
    record: bool
    gravity_m_s2: float
    girder: Girder
    trolley: Trolley
    drivetrain: Drivetrain
    rope: Rope
    brakes: tuple[Brake, ...]
    simulation: Simulation
    values: Mapping[str, Any] = field(repr=False, compare=False, default_factory=dict)
    safety: Safety = field(default_factory=Safety)
    # the scenario's fault schedule (model.faults.ScheduledFault): not a flat key, not a ROS
    # parameter
    faults: tuple = ()

    def with_overrides(self, overrides: Mapping[str, Any]) -> "Config":
        """A new validated Config with some flat keys changed (the fault schedule kept)."""
        return build_config({**self.values, **coerce_values(overrides)}, faults=self.raw_faults)

    @property
    def raw_faults(self) -> list:
        """The fault schedule as YAML would give it (for with_overrides, recordings)."""
        return [fault_entry(f) for f in self.faults]


# --------------------------------------------------------------------------- loading

def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mapping -> {dotted key: leaf value}.

    A key reached twice (``brakes.brake4.delay_s: 0.1`` next to ``brakes: {brake4: {delay_s:
    0.2}}``) raises ConfigError instead of silently keeping one of the values."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        if not isinstance(key, str):
            raise ConfigError(f"{prefix}{key!r}: keys must be strings")
        full = prefix + key
        leaves = flatten(value, full + ".") if isinstance(value, Mapping) else {full: value}
        for leaf in leaves:
            if leaf in flat:
                raise ConfigError(f"{leaf}: given twice (as a dotted key and as nested keys); "
                                  "allowed: each key once")
        flat.update(leaves)
    return flat


def config_dir() -> Path:
    """The shipped config/ directory: ROS share dir, source checkout or pip data dir."""
    candidates = []
    try:  # a ROS workspace (colcon install) sets AMENT_PREFIX_PATH
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory("crane_brake_sim")) / "config")
    except Exception:  # noqa: BLE001 - not in a ROS environment or package not indexed
        pass
    candidates.append(Path(__file__).resolve().parents[2] / "config")
    candidates.append(Path(sys.prefix) / "share" / "crane_brake_sim" / "config")
    for c in candidates:
        if (c / "crane_32t.yaml").is_file():
            return c
    raise ConfigError("cannot find the shipped config directory (looked in "
                      + ", ".join(str(c) for c in candidates) + ")")


def default_config_file() -> Path:
    return config_dir() / "crane_32t.yaml"


class _DuplicateKey(yaml.YAMLError):
    def __init__(self, key: Any, line: int, first_line: int):
        super().__init__(f"key {key!r} given twice")
        self.key, self.line, self.first_line = key, line, first_line


# libyaml's parser where PyYAML has it (the wheels do): a scenario and its base load in a few
# ms instead of ~40 (a part of every command line's start-up); the same safe constructors
_SafeLoader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _StrictLoader(_SafeLoader):
    """A safe loader that refuses a key given twice in one mapping (PyYAML keeps the last
    one without a word, so a typo'd copy of a line would silently win)."""


def _construct_unique_mapping(loader: _StrictLoader, node: yaml.MappingNode, deep: bool = False):
    first_line: dict[Any, int] = {}
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":  # "<<": merged keys may be overridden
            continue
        key = loader.construct_object(key_node, deep=True)
        try:
            if key in first_line:
                raise _DuplicateKey(key, key_node.start_mark.line + 1, first_line[key])
        except TypeError:  # unhashable key: SafeLoader reports it below
            continue
        first_line[key] = key_node.start_mark.line + 1
    return yaml.constructor.SafeConstructor.construct_mapping(loader, node, deep=deep)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                              _construct_unique_mapping)



def load_yaml_text(text: str, path: str | os.PathLike) -> Any:
    """Parse YAML ``text`` read from ``path``, refusing duplicate keys (ConfigError names the
    key, the file and both lines)."""
    try:
        return yaml.load(text, Loader=_StrictLoader)
    except _DuplicateKey as exc:
        raise ConfigError(f"{path}:{exc.line}: key {exc.key!r} given twice (first at line "
                          f"{exc.first_line}); allowed: each key once per mapping") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})") from None


def read_text_file(path: Path) -> str:
    """The UTF-8 text of a configuration file; ConfigError naming the file if it cannot be
    read or is not text (a binary file given by mistake)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a text file (byte 0x{data[exc.start]:02x} at offset "
                          f"{exc.start} is not UTF-8); expected a YAML configuration") from None


_TREES: dict[tuple, Any] = {}


def _file_tree(path: Path) -> Any:
    """The YAML tree of a configuration file, parsed once per load however many readers
    want it (the flat keys, the ``faults:`` list, the ``extends:`` chain each used to parse
    it again: four parses of a long schedule); keyed by path, size and modification time.
    The trees are shared: callers do not change them."""
    try:
        st = path.stat()
        key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    except OSError:
        key = None
    if key is not None and key in _TREES:
        return _TREES[key]
    tree = load_yaml_text(read_text_file(path), path)
    if key is not None:
        if len(_TREES) >= 32:
            _TREES.clear()
        _TREES[key] = tree
    return tree


def read_yaml(path: str | os.PathLike, _chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """Flat keys of one YAML file; follows ``extends:`` (a base file relative to this one).

    ``_chain`` holds the files that extend this one, to refuse a cycle of ``extends:``."""
    path = Path(path)
    here = path.resolve()
    if here in _chain:
        cycle = " -> ".join(str(p) for p in (*_chain[_chain.index(here):], here))
        raise ConfigError(f"{_chain[-1]}: extends: {path}: cycle of extends ({cycle}); "
                          "allowed: a chain of base files that ends")
    tree = _file_tree(path)
    if tree is None:
        tree = {}
    if not isinstance(tree, Mapping):
        raise ConfigError(f"{path}: top level must be a mapping of keys")
    tree = dict(tree)
    base = tree.pop("extends", None)
    tree.pop("description", None)
    tree.pop("faults", None)  # a list, not flat keys: read_faults
    flat: dict[str, Any] = {}
    if base is not None:
        flat.update(read_yaml((path.parent / str(base)), (*_chain, here)))
    try:
        tree = flatten(tree)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    for key, value in tree.items():
        try:
            flat[key] = field_for(key).coerce(value)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None
    return flat


def load_config(*files: str | os.PathLike, overrides: Mapping[str, Any] | None = None) -> Config:
    """Load and validate a configuration.

    ``files`` are merged in order (a later file overrides an earlier one). A file that
    does not name a base with ``extends:`` is layered on the shipped 32 t crane. With no
    files the shipped default is used. ``overrides`` are flat keys (``--set`` syntax).
    """
    flat: dict[str, Any] = {}
    for i, f in enumerate(files or [default_config_file()]):
        values = read_yaml(f)
        # the first file, or the file its chain of extends: ends in, is layered on the
        # shipped crane unless that is the shipped crane itself
        if i == 0 and _chain_end(f).resolve() != default_config_file().resolve():
            values = {**read_yaml(default_config_file()), **values}
        flat.update(values)
    flat.update(coerce_values(overrides or {}))
    faults, faults_file = None, None
    for f in files or [default_config_file()]:
        raw = read_faults(f)
        if raw is not None:  # a later file's schedule replaces an earlier one's
            faults, faults_file = raw, f
    try:
        return build_config(flat, faults=faults)
    except ConfigError as exc:
        if faults_file is not None and str(exc).startswith("faults"):
            raise ConfigError(f"{faults_file}: {exc}") from None
        raise


def read_faults(path: str | os.PathLike, _chain: tuple[Path, ...] = ()) -> list | None:
    """The raw ``faults:`` list of a YAML file or of the file it extends (None: none)."""
    path = Path(path)
    here = path.resolve()
    if here in _chain:
        return None  # read_yaml reports the cycle
    tree = _file_tree(path)
    if not isinstance(tree, Mapping):
        return None
    if "faults" in tree:
        return tree["faults"] if tree["faults"] is not None else []
    base = tree.get("extends")
    return read_faults(path.parent / str(base), (*_chain, here)) if base is not None else None


def fault_entry(fault) -> dict:
    """A ScheduledFault as its YAML entry."""
    from .actions import BrakeRelease, SensorFault

    a = fault.action
    entry: dict[str, Any] = {"at_s": fault.at_s}
    if isinstance(a, SensorFault):
        entry.update(sensor=a.sensor, mode=a.mode)
        if a.mode == "bias":
            entry["value"] = a.value
    elif isinstance(a, BrakeRelease):
        entry.update(brake=a.brake, released=a.released)
    else:
        entry["brake"] = a.brake
        entry.update({k: getattr(a, k) for k in ("failed", "capacity_factor", "delay_s")
                      if getattr(a, k) is not None})
    return entry


def _chain_end(path: str | os.PathLike) -> Path:
    """The last file of ``path``'s chain of ``extends:`` (``path`` itself without one)."""
    path, seen = Path(path), set()
    while _has_extends(path) and path.resolve() not in seen:
        seen.add(path.resolve())
        tree = _file_tree(path) or {}
        path = path.parent / str(tree["extends"])
    return path


def _has_extends(path: str | os.PathLike) -> bool:
    try:
        tree = _file_tree(Path(path)) or {}
    except (OSError, ValueError, yaml.YAMLError):  # read_yaml has reported it already
        return False
    return isinstance(tree, Mapping) and "extends" in tree


def limit_switch_at_start(config: Config) -> str:
    """Why a run of ``config`` would be stopped by a limit switch at its very start ('' if
    not): the rope starts at or beyond the upper limit while hoisting, or at the lower limit
    while lowering. Such a run (the paper's scenario A as it is, l0 = 2 m hoisting) has no
    running phase in the node: a controller under test never gets to send the stop."""
    l0, rope, n0 = config.rope_length_m, config.rope, config.motor_speed_rpm
    if n0 > 0 and l0 <= rope.upper_limit_rope_length_m:
        return (f"rope_length_m = {l0:g} m is at or above the upper limit switch "
                f"(crane.rope.upper_limit_rope_length_m = {rope.upper_limit_rope_length_m:g} m) "
                f"while hoisting (motor_speed_rpm = {n0:g}): the limit switch stops the crane "
                "at t = 0; start lower (a longer rope_length_m) to approach it")
    if n0 < 0 and l0 >= rope.lower_limit_rope_length_m:
        return (f"rope_length_m = {l0:g} m is at the lower limit switch "
                f"(crane.rope.lower_limit_rope_length_m = {rope.lower_limit_rope_length_m:g} m) "
                f"while lowering (motor_speed_rpm = {n0:g}): the limit switch stops the crane "
                "at t = 0; start higher (a shorter rope_length_m) to approach it")
    return ""


def parse_overrides(items: Iterable[str]) -> dict[str, Any]:
    """``["key=value", ...]`` (CLI ``--set``) -> {key: coerced value}."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected key=value")
        key, text = item.split("=", 1)
        key = key.strip()
        out[key] = field_for(key).coerce(text.strip())
    return out


def build_config(flat: Mapping[str, Any], faults: Any = None) -> Config:
    """Validate a complete flat key map (already type-coerced) into a Config; ``faults``: the
    raw YAML ``faults:`` list (model.faults.parse_faults)."""
    flat = coerce_values(flat)
    missing = [k for k, f in SCHEMA.items() if f.required and k not in flat]
    if missing:
        raise ConfigError(f"{missing[0]}: missing ({SCHEMA[missing[0]].description}; "
                          f"must be {SCHEMA[missing[0]].allowed()})")

    brakes = _build_brakes(flat)
    g = lambda prefix: {k[len(prefix):]: v for k, v in flat.items() if k.startswith(prefix)}
    dt = g("crane.drivetrain.")
    drivetrain = Drivetrain(
        inertia_kgm2={k.split(".")[-1]: v for k, v in dt.items() if k.startswith("inertia_kgm2.")},
        stiffness_Nm_per_rad={k.split(".")[-1]: v for k, v in dt.items()
                              if k.startswith("stiffness_Nm_per_rad.")},
        damping_coefficient_s=dt["damping_coefficient_s"], gear_ratio=dt["gear_ratio"],
        efficiency=dt["efficiency"], rated_speed_rpm=dt["rated_speed_rpm"])
    cfg = Config(
        motor_speed_rpm=flat["motor_speed_rpm"], payload_mass_kg=flat["payload_mass_kg"],
        trolley_position_m=flat["trolley_position_m"], rope_length_m=flat["rope_length_m"],
        girder_modes=flat["girder_modes"], publish_rate_hz=flat["publish_rate_hz"],
        status_rate_hz=flat["status_rate_hz"], record_dir=flat["record_dir"], record=flat["record"],
        gravity_m_s2=flat["gravity_m_s2"],
        girder=Girder(**g("crane.girder.")), trolley=Trolley(**g("crane.trolley.")),
        drivetrain=drivetrain, rope=Rope(**g("crane.rope.")), brakes=brakes,
        simulation=Simulation(**g("simulation.")), values=dict(flat),
        safety=_build_safety(flat),
        faults=parse_faults(faults, [b.name for b in brakes], flat["simulation.pre_stop_s"]))
    _cross_check(cfg)
    return cfg


def _build_safety(flat: Mapping[str, Any]) -> Safety:
    v = lambda key: flat.get(key, SCHEMA[key].default)
    return Safety(overspeed_factor=v("safety.overspeed_factor"),
                  max_rope_length_m=v("safety.max_rope_length_m"),
                  ground_rope_length_m=v("safety.ground_rope_length_m"),
                  shaft_torque_limit_Nm=v("safety.design_limits.shaft_torque_Nm"),
                  rope_force_limit_N=v("safety.design_limits.rope_force_N"))


@dataclass(frozen=True)
class Drive:
    """The hoist drive's settings (``drive.*``; not in the paper): a PI speed loop on the
    motor speed with a torque limit, and the speed reference's ramps. High-speed side."""

    speed_loop_bandwidth_rad_s: float
    speed_loop_damping: float
    torque_limit_Nm: float
    accel_rpm_per_s: float
    decel_rpm_per_s: float
    brake_speed_rpm: float
    torque_ramp_down_s: float
    takeover_torque_limit_Nm: float
    creep_speed_rpm: float


def drive_settings(config: Config) -> Drive:
    """The ``drive.*`` keys of ``config`` (their defaults where not given)."""
    return Drive(**{f: config.values.get("drive." + f, SCHEMA["drive." + f].default)
                    for f in Drive.__dataclass_fields__})


def stop_category(config: Config) -> int:
    """IEC 60204-1 stop category of the run's stops (0: the paper's emergency stop)."""
    return int(config.values.get("stop_category", SCHEMA["stop_category"].default))


def _build_brakes(flat: Mapping[str, Any]) -> tuple[Brake, ...]:
    names: dict[str, dict[str, Any]] = {}
    for key, value in flat.items():
        m = _BRAKE_KEY.match(key)
        if m:
            names.setdefault(m.group(1), {})[m.group(2)] = value
    if not names:
        raise ConfigError("brakes: no brake configured (need at least one brakes.<name>.body)")
    brakes = []
    complete = sorted(n for n, v in names.items() if "body" in v)
    for name, values in names.items():
        if "body" not in values:
            raise ConfigError(f"brakes.{name}: unknown brake; configured brakes: "
                              f"{', '.join(complete) or 'none'} (a new brake needs all of "
                              f"{', '.join('brakes.' + name + '.' + k for k in BRAKE_FIELDS)})")
        for setting in BRAKE_FIELDS:
            if setting not in values:
                f = field_for(f"brakes.{name}.{setting}")
                raise ConfigError(f"brakes.{name}.{setting}: missing ({f.description}; "
                                  f"must be {f.allowed()})")
        brakes.append(Brake(name=name, **values))
    bodies = [b.body for b in brakes]
    for b in brakes:
        if bodies.count(b.body) > 1:
            raise ConfigError(f"brakes.{b.name}.body = {b.body!r}: another brake already acts on "
                              f"{b.body}; allowed: one brake per body among {', '.join(BRAKE_BODIES)}")
    return tuple(sorted(brakes, key=lambda b: b.body))


def _cross_check(cfg: Config) -> None:
    tr, gd, rope, dt = cfg.trolley, cfg.girder, cfg.rope, cfg.drivetrain
    if cfg.trolley_position_m + tr.wheelbase_m > gd.span_m:
        raise ConfigError(
            f"trolley_position_m = {cfg.trolley_position_m:g}: must be <= span - wheelbase = "
            f"{gd.span_m - tr.wheelbase_m:g} m (both trolley wheels on the girders)")
    for key, v in (("cog_offset_m", tr.cog_offset_m), ("drum_offset_m", tr.drum_offset_m)):
        if v > tr.wheelbase_m:
            raise ConfigError(f"crane.trolley.{key} = {v:g}: must be <= wheelbase {tr.wheelbase_m:g} m")
    if rope.upper_limit_rope_length_m >= rope.lower_limit_rope_length_m:
        raise ConfigError(
            f"crane.rope.upper_limit_rope_length_m = {rope.upper_limit_rope_length_m:g}: must be < "
            f"crane.rope.lower_limit_rope_length_m = {rope.lower_limit_rope_length_m:g}")
    if cfg.rope_length_m > rope.lower_limit_rope_length_m:
        raise ConfigError(
            f"rope_length_m = {cfg.rope_length_m:g}: must be <= lower limit switch length "
            f"{rope.lower_limit_rope_length_m:g} m")
    if cfg.safety.max_rope_length_m <= rope.lower_limit_rope_length_m:
        raise ConfigError(
            f"safety.max_rope_length_m = {cfg.safety.max_rope_length_m:g}: must be > "
            f"crane.rope.lower_limit_rope_length_m = {rope.lower_limit_rope_length_m:g} m (the rope "
            "left on the drum at the lower limit switch)")
    bodies = {b.body for b in cfg.brakes}
    for end, shaft in (("J1", "k1"), ("J6", "k5")):
        if end in bodies:
            for key, table in ((end, dt.inertia_kgm2), (shaft, dt.stiffness_Nm_per_rad)):
                if key not in table:
                    sub = "inertia_kgm2" if key.startswith("J") else "stiffness_Nm_per_rad"
                    raise ConfigError(f"crane.drivetrain.{sub}.{key}: missing (a brake acts on {end})")


def check_action(action) -> None:
    """ValueError (one line: the value and what is allowed) for an action no crane can take;
    the node refuses it as it refuses a bad parameter, and keeps running. A speed command is
    bounded as the ``motor_speed_rpm`` parameter is (a command of 1e9 rpm was applied, "reached
    at 1404493 s")."""
    if isinstance(action, SpeedCommand):
        field = SCHEMA["motor_speed_rpm"]
        try:
            field.coerce(action.rpm)
        except ConfigError:
            raise ValueError(f"speed_command = {action.rpm!r} rpm: must be {field.allowed()} "
                             "(the drive's speed range, as motor_speed_rpm)") from None

