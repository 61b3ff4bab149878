r"""The scenario-file schema: strict pydantic v2 models, one per TOML table.

Every model forbids unknown keys, refuses NaN and Inf, and does not coerce types (a
string where a number is expected is an error, an integer where a float is expected is
accepted). Every field's ``description`` states its meaning and unit; the user guide's key
reference (docs/scenario.md) is generated from these descriptions
(:func:`tvic.scenario.docs.key_reference`).

Checks that need the robot (dimensions, SPD matrices over time, parameter counts) happen
after the schema, in :mod:`tvic.scenario.build`; both phases collect every error of the
file before raising one :class:`tvic.errors.ConfigError`.
"""
from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal, Optional, Union

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field
from pydantic_core import PydanticCustomError
from ..simulation.layout import FIELDS as _FIELDS

#: Largest number of numbers in one array of a scenario file (a hostile file with a
#: huge array is refused before anything is allocated from it).
MAX_ARRAY = 100_000
#: Largest nesting depth of piecewise profiles.
MAX_DEPTH = 8
#: Largest number of controllers in one scenario.
MAX_CONTROLLERS = 16
#: Largest number of metric windows.
MAX_WINDOWS = 64


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


# --- value types ------------------------------------------------------------------------

def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


#: Largest magnitude of any number in an array of a scenario file (physical quantities in
#: SI units; larger values are typing errors or hostile input).
MAX_MAGNITUDE = 1e12


def _array_check(x, depth: int = 0):
    """(ok, count, shape) for a number or a rectangular nested list of finite numbers."""
    if _is_number(x):
        if isinstance(x, int):  # an int beyond float range must not reach float()
            return abs(x) <= MAX_MAGNITUDE, 1, ()
        return math.isfinite(x) and abs(x) <= MAX_MAGNITUDE, 1, ()
    if not isinstance(x, list) or depth > 3 or len(x) == 0:
        return False, 0, None
    total, shape = 0, None
    for item in x:
        ok, cnt, sh = _array_check(item, depth + 1)
        if not ok:
            return False, 0, None
        if shape is None:
            shape = sh
        elif sh != shape:
            return False, 0, None
        total += cnt
        if total > MAX_ARRAY:
            raise PydanticCustomError(
                "array_too_large", "expected at most {limit} numbers in one array, got more",
                {"limit": MAX_ARRAY})
    return True, total, (len(x),) + shape


def _array(x):
    if isinstance(x, list) and len(x) > MAX_ARRAY:
        raise PydanticCustomError("array_too_large",
                                  "expected at most {limit} numbers in one array, got {n}",
                                  {"limit": MAX_ARRAY, "n": len(x)})
    ok, _, _ = _array_check(x)
    if not ok:
        raise PydanticCustomError(
            "not_array",
            "expected a finite number of magnitude <= 1e12 or a non-empty rectangular array "
            "of such numbers (nested lists, at most 4 levels)")
    return x


def _array_or(*words):
    def check(x):
        if isinstance(x, str):
            if x in words:
                return x
            raise PydanticCustomError("bad_word", "expected one of {words} or an array of numbers",
                                      {"words": ", ".join(repr(w) for w in words)})
        return _array(x)
    return check


#: A number or a (nested) list of numbers; dimensions are checked against the robot later.
Array = Annotated[Any, BeforeValidator(_array)]
PosFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]
Time = Annotated[float, Field(ge=0, le=1e6)]
_LABEL = re.compile(r"^[A-Za-z][A-Za-z0-9_.-]{0,39}$")


def _label(x):
    if not isinstance(x, str) or not _LABEL.match(x):
        raise PydanticCustomError(
            "bad_label", "expected a name of 1-40 letters, digits, '_', '.', '-' starting "
                         "with a letter")
    return x


Label = Annotated[str, BeforeValidator(_label)]


# --- profiles ---------------------------------------------------------------------------

class ConstantSpec(_Strict):
    """A constant value."""

    shape: Literal["constant"] = Field(description="constant value")
    value: Array = Field(description="the value, in the unit of the quantity; for K(t)/D(t) "
                         "a number (times the identity), a vector (the diagonal) or an n x n "
                         "matrix; for vectors a number applies to every joint")


class SinusoidSpec(_Strict):
    """``offset + amplitude sin(omega t + phase)`` per channel (diagonal for K, D)."""

    shape: Literal["sinusoid"] = Field(description="offset + amplitude * sin(omega t + phase)")
    offset: Array = Field(description="offset, in the unit of the quantity; number or one per joint")
    amplitude: Array = Field(description="amplitude, unit of the quantity; number or one per joint")
    omega: Optional[Array] = Field(None, description="angular frequency [rad/s]; number or one "
                                   "per joint; give exactly one of omega and frequency")
    frequency: Optional[Array] = Field(None, description="frequency [Hz] (omega = 2 pi frequency); "
                                       "alternative to omega")
    phase: Array = Field(0.0, description="phase [rad]; number or one per joint")


class WaypointsSpec(_Strict):
    """Interpolation through waypoints, inline or from a CSV file."""

    shape: Literal["waypoints"] = Field(description="interpolation through waypoints, held "
                                        "constant before the first and after the last")
    times: Optional[list[Time]] = Field(None, max_length=MAX_ARRAY, description="strictly "
                                        "increasing waypoint times [s] (inline form)")
    values: Optional[Array] = Field(None, description="one value per time (inline form): a "
                                    "vector per row, or for K/D a diagonal or n x n matrix per row")
    csv: Optional[str] = Field(None, description="CSV file relative to the scenario file: first "
                               "column time [s], then n values (vectors, diagonals) or n*n "
                               "values (full matrices, row-major); an optional header line; "
                               "alternative to times/values")
    interpolation: Literal["linear", "minimum_jerk"] = Field(
        "linear", description="'linear' (piecewise linear, the rate is bounded) or "
        "'minimum_jerk' (quintic rest-to-rest between waypoints, C2)")


class StepSpec(_Strict):
    """``value`` on ``(t_on, t_off]``, zero elsewhere."""

    shape: Literal["step"] = Field(description="value on (t_on, t_off], zero elsewhere")
    value: Array = Field(description="value while on, unit of the quantity; number or one per joint")
    t_on: Time = Field(description="switch-on time [s] (exclusive)")
    t_off: Optional[Time] = Field(None, description="switch-off time [s] (inclusive); omitted: "
                                  "stays on")


class PaperSpec(_Strict):
    """The paper's profile (2-joint robots): K of Table 2, q_d of (39), tau_e of (40)."""

    shape: Literal["paper"] = Field(description="the paper's profile: K(t) = diag(5 + 4 sin(pi t), "
                                    "5 - 4 cos(pi t)) (stiffness), (39) (trajectory), (40) (load)")


class PiecewiseSpec(_Strict):
    """Profiles joined in time: piece i holds on (ends[i-1], ends[i]]."""

    shape: Literal["piecewise"] = Field(description="profiles joined in time")
    ends: list[Time] = Field(max_length=1000, description="strictly increasing switching times "
                             "[s], one fewer than pieces; piece i holds on (ends[i-1], ends[i]]")
    pieces: list["ProfileSpec"] = Field(min_length=1, max_length=1001,
                                        description="the profiles (inline tables with a 'shape')")


ProfileSpec = Annotated[Union[ConstantSpec, SinusoidSpec, WaypointsSpec, StepSpec, PaperSpec,
                              PiecewiseSpec], Field(discriminator="shape")]
PiecewiseSpec.model_rebuild()

PROFILE_SPECS = {c.model_fields["shape"].annotation.__args__[0]: c for c in
                 (ConstantSpec, SinusoidSpec, WaypointsSpec, StepSpec, PaperSpec, PiecewiseSpec)}


#: Values of the [load] table's ``sign`` key (1: (1) as written; -1: the opposite reading of
#: the paper's load, SPEC section 4). The rest of the [load] table is a profile.
def _sign(x):
    if isinstance(x, bool) or not isinstance(x, int) or x not in (1, -1):
        raise PydanticCustomError("bad_sign", "expected the integer 1 or -1")
    return x


LoadSign = Annotated[int, BeforeValidator(_sign)]


# --- robot ------------------------------------------------------------------------------

class Planar2RParams(_Strict):
    """Link parameters of the analytic planar 2R (paper Table 1 by default)."""

    m1: PosFloat = Field(2.0, description="mass of link 1 [kg]")
    m2: PosFloat = Field(2.0, description="mass of link 2 [kg]")
    L1: PosFloat = Field(0.5, description="length of link 1 [m]")
    L2: PosFloat = Field(0.6, description="length of link 2 [m] (kinematics only)")
    Lc1: NonNegFloat = Field(0.3, description="joint 1 to centre of mass of link 1 [m]")
    Lc2: NonNegFloat = Field(0.4, description="joint 2 to centre of mass of link 2 [m]")
    I1: NonNegFloat = Field(0.18, description="inertia of link 1 about its centre of mass [kg m^2]")
    I2: NonNegFloat = Field(0.32, description="inertia of link 2 about its centre of mass [kg m^2]")


class NominalSpec(_Strict):
    """The controller's nominal model: the true parameters with a mismatch."""

    scale: Array = Field(1.0, description="factor on the true parameter vector rho (number or one "
                         "per parameter) [-]; exact for any model since dynamics are linear in rho")
    rho: Optional[Array] = Field(None, description="explicit nominal parameter vector (model "
                                 "units, see the robot's parameter_names); overrides scale")
    mass_scale: Optional[PosFloat] = Field(None, description="factor on every body's mass [-] "
                                           "(tvic.models.mismatch.perturbed)")
    inertia_scale: Optional[PosFloat] = Field(None, description="factor on every body's inertia "
                                              "about its centre of mass [-] (default mass_scale)")
    com_offset: Optional[Array] = Field(None, description="shift of every body's centre of mass "
                                        "in its joint frame [m]: a 3-vector, or one per body")
    payload_mass: Optional[NonNegFloat] = Field(None, description="a payload [kg] at the tool "
                                                "frame that the nominal model assumes")


class PayloadSpec(_Strict):
    """A payload the real plant picks up during the run (the controllers do not know it)."""

    mass: PosFloat = Field(description="payload mass [kg]")
    com: Array = Field([0.0, 0.0, 0.0], description="payload centre of mass in the tool "
                       "frame [m] (3-vector)")
    t_pick: Time = Field(description="time the payload is attached [s] (on (t_pick, t_release])")
    t_release: Optional[Time] = Field(None, description="time the payload is released [s]; "
                                      "omitted: kept")


class RobotSpec(_Strict):
    """The plant."""

    name: Optional[str] = Field(None, max_length=200, description="a known robot: 'planar2r' "
                                "(the paper's analytic 2R), or a name tvic.load_robot knows "
                                "('panda', 'ur5'); give exactly one of name and urdf")
    urdf: Optional[str] = Field(None, max_length=4096, description="URDF file; a relative path is "
                                "relative to the scenario file's folder and may not leave it")
    gravity: Optional[Array] = Field(None, description="planar2r: in-plane g [m/s^2] >= 0 "
                                     "(default 0, the paper's horizontal arm); URDF robots: "
                                     "3-vector in the base frame [m/s^2] (default [0, 0, -9.81]) "
                                     "or a number g meaning [0, 0, -g]")
    locked_joints: list[Annotated[str, Field(max_length=200)]] = Field(
        [], max_length=100, description="URDF robots: joints locked at their neutral position "
        "(e.g. the Panda's fingers; 'panda' locks them by default)")
    base_parameters: bool = Field(False, description="URDF robots: adapt the identifiable base "
                                  "parameters instead of 10 per body (reduction seeded by "
                                  "scenario.seed)")
    parameters: Optional[Planar2RParams] = Field(None, description="planar2r: link parameters "
                                                 "(default Table 1)")
    nominal: NominalSpec = Field(NominalSpec(), description="the nominal model used by "
                                 "controllers whose model is 'nominal'")
    payload: Optional[PayloadSpec] = Field(None, description="a payload picked up by the real "
                                           "plant during the run")


# --- robust adaptation, plant effects, actuation limits (issue 13) ----------------------

class AdaptationSpec(_Strict):
    """Robust options of the MRAC adaptation law (11) (tvic.controllers.Adaptation)."""

    projection: Literal["none", "box", "physical"] = Field(
        "none", description="'box': keep rho_hat in [lower, upper] (needs a diagonal Gamma); "
        "'physical' (URDF robots, not with base_parameters): every body's pseudo-inertia "
        ">= eps I, with the block Gamma of Adaptation.physical_gamma (Gamma a number c: "
        "blockdiag(c G); a matrix must have that structure)")
    eps: PosFloat = Field(1e-6, description="'physical': floor on the eigenvalues of every "
                          "body's pseudo-inertia [kg, kg m, kg m^2]")
    lower: Optional[Array] = Field(None, description="box lower bounds, p numbers [model units]")
    upper: Optional[Array] = Field(None, description="box upper bounds, p numbers [model units]")
    step: NonNegFloat = Field(0.0, description="update step h of the projection's discrete cap [s] "
                              "(dt, or the control period when sampled; 0: off, the state may "
                              "then leave the box by one step)")
    sigma: NonNegFloat = Field(0.0, description="sigma-modification leakage: adds -sigma "
                               "Gamma^-1 (rho_hat - center) to the update")
    e_mod: NonNegFloat = Field(0.0, description="e-modification gain nu [1/rad]: adds -nu |s| "
                               "Gamma^-1 (rho_hat - center)")
    dead_zone: NonNegFloat = Field(0.0, description="no adaptation while |s|_2 <= dead_zone "
                                   "[rad/s]")
    center: Annotated[Any, BeforeValidator(_array_or("zero", "true", "nominal"))] = Field(
        "zero", description="point the leakage pulls towards: 'zero', 'true', 'nominal' or p "
        "numbers [model units]")


class PlantEffectsSpec(_Strict):
    """Friction and an unmeasured disturbance of the true plant (tvic.simulation.PlantEffects)."""

    coulomb: Array = Field(0.0, description="Coulomb friction level f_c [Nm]: number or one "
                           "per joint, >= 0")
    viscous: Array = Field(0.0, description="viscous friction f_v [Nm s/rad]: number or one "
                           "per joint, >= 0")
    coulomb_velocity: PosFloat = Field(1e-2, description="smoothing velocity v_c of "
                                       "f_c tanh(dq / v_c) [rad/s]")
    disturbance: Optional["ProfileSpec"] = Field(None, description="unmeasured disturbance "
                                                 "torque d(t) [Nm] (a profile; law (36) does "
                                                 "not see it)")


class ActuationSpec(_Strict):
    """Actuation limits applied by default where the robot has them."""

    effort_limits: bool = Field(True, description="saturate the torque at the robot's effort "
                                "limits (URDF) when the chain has no saturation element")


# --- controllers ------------------------------------------------------------------------

ModelChoice = Literal["true", "nominal", "zero"]


class MRACSpec(_Strict):
    """The MRAC time-varying impedance controller, (10), (11) with the Theorem 2 gains (27)."""

    type: Literal["mrac"] = Field(description="MRAC (the paper's controller)")
    label: Optional[Label] = Field(None, description="name in tables and figures (default: type, "
                                   "made unique)")
    gamma: PosFloat = Field(0.04, le=1e6, description="Theorem 2 coefficient gamma [kg m^2/s] "
                            "(Lambda = gamma M^-1, K_D = K M / gamma - C)")
    Gamma: Array = Field(80.0, description="adaptation weight Gamma [model units]: a number "
                         "(times I; with adaptation.projection = 'physical' the c of "
                         "blockdiag(c G)), a diagonal, or a p x p SPD matrix")
    gain_model: Literal["true", "nominal", "estimate"] = Field(
        "true", description="M, C in the gains (27): 'true' (paper), 'nominal' (the robot's "
        "nominal model), 'estimate' (rho_hat, guarded by mass_floor)")
    include_lambda_dot: bool = Field(True, description="use the exact q_r'' with the "
                                     "Lambda' e term (false: drop it, as the proof of Theorem 2)")
    force_compensation: bool = Field(False, description="law (36): subtract the measured tau_e")
    adapt: bool = Field(True, description="integrate (11) (false: frozen rho_hat)")
    mass_floor: PosFloat = Field(1e-2, description="smallest eigenvalue enforced on M(rho_hat) "
                                 "with gain_model = 'estimate' [kg m^2]")
    rho0: Annotated[Any, BeforeValidator(_array_or("zero", "true", "nominal"))] = Field(
        "zero", description="initial estimate rho_hat(0): 'zero' (paper), 'true', 'nominal' "
        "or a vector of p numbers [model units]")
    adaptation: AdaptationSpec = Field(AdaptationSpec(), description="robust options of the "
                                       "adaptation law (docs/robustness.md)")
    soft_start: NonNegFloat = Field(0.0, description="safe start T [s]: the torque is "
                                    "multiplied by (1 - cos(pi t / T)) / 2 for t < T (0: off)")


class ComparisonSpec(_Strict):
    """The paper's comparison controller (SPEC section 4's reading of He et al. 2020)."""

    type: Literal["comparison"] = Field(description="law (4) with H = M^, D(t) from (32), no "
                                        "adaptation")
    label: Optional[Label] = Field(None, description="name in tables and figures")
    gamma: PosFloat = Field(0.04, le=1e6, description="gamma of the damping (32) [kg m^2/s]")
    law_model: ModelChoice = Field("zero", description="model in law (4): 'zero' (the paper's "
                                   "reading: tau_a = -D e' - K e), 'true' or 'nominal'")
    damping_model: Literal["true", "nominal", "zero"] = Field("true", description="M in (32): 'true', 'nominal' or 'zero' (D = gamma I, the zero-parameter model)")
    alpha: PosFloat = Field(1.0, description="alpha of the logged Lyapunov function (Remark 1) [1/s]")


class ModelBasedSpec(_Strict):
    """The model-based time-varying impedance law (4) (Kronander-Billard)."""

    type: Literal["model_based"] = Field(description="law (4)")
    label: Optional[Label] = Field(None, description="name in tables and figures")
    model: ModelChoice = Field("true", description="model of the law: 'true' (Lemma 1), "
                               "'nominal' or 'zero'")
    H: Annotated[Any, BeforeValidator(_array_or("model"))] = Field(
        "model", description="target inertia H [kg m^2]: 'model' (H = M^(q), no acceleration "
        "feedback) or a constant SPD matrix (number, diagonal or n x n)")
    damping_gamma: Optional[PosFloat] = Field(None, le=1e6, description="if set, D(t) = gamma I + "
                                              "K(t) M / gamma (32) [kg m^2/s]; otherwise the "
                                              "scenario's [damping] profile is used")
    alpha: PosFloat = Field(1.0, description="alpha of conditions (3) and Remark 1's V [1/s]")


ControllerSpec = Annotated[Union[MRACSpec, ComparisonSpec, ModelBasedSpec],
                           Field(discriminator="type")]
CONTROLLER_SPECS = {"mrac": MRACSpec, "comparison": ComparisonSpec, "model_based": ModelBasedSpec}


# --- the rest ---------------------------------------------------------------------------

class ScenarioInfo(_Strict):
    name: Optional[Label] = Field(None, description="scenario name (default: the file name)")
    description: str = Field("", max_length=10_000, description="free text for the report")
    variant: Optional[str] = Field(None, max_length=80, description="which variant of the "
                                   "study this file is (shown in figure titles), e.g. "
                                   "'load sign as written'")
    seed: int = Field(0, ge=0, le=2**32 - 1, description="seed of every random choice (URDF base "
                      "parameter reduction); --seed overrides it")


class InitialSpec(_Strict):
    q: Annotated[Any, BeforeValidator(_array_or("desired"))] = Field(
        "desired", description="q(0) [rad]: 'desired' (q_d(0), SPEC default) or one per joint")
    dq: Array = Field(0.0, description="q'(0) [rad/s]: number or one per joint")


class SimulationSpec(_Strict):
    horizon: PosFloat = Field(description="final time [s], a whole number of steps dt")
    dt: PosFloat = Field(1e-3, le=1.0, description="integration step [s]")
    control: Literal["continuous", "sampled"] = Field(
        "continuous", description="controller at every RK4 stage, or sampled with a "
        "zero-order hold")
    control_period: Optional[PosFloat] = Field(None, description="sampling period [s], a whole "
                                               "multiple of dt (sampled control only; default dt)")
    method: Literal["rk4", "scipy"] = Field("rk4", description="fixed-step RK4 or adaptive DOP853 "
                                            "(continuous control only)")
    rtol: PosFloat = Field(1e-10, lt=1, description="relative tolerance of method = 'scipy' [-]")
    atol: PosFloat = Field(1e-12, lt=1, description="absolute tolerance of method = 'scipy'")
    specialize: bool = Field(False, description="compile the loop for this configuration "
                             "(about twice as fast, the same numbers; one compilation of "
                             "about a minute per configuration, cached; method = 'rk4')")


#: The signals a run logs (the one layout, :mod:`tvic.simulation.layout`).
SIGNALS = tuple(f.name for f in _FIELDS)


class LogSpec(_Strict):
    signals: Union[Literal["all"], list[Literal[SIGNALS]]] = Field(
        "all", description="signals written to signals.npz: 'all' or a list of "
        + ", ".join(SIGNALS) + " ('t' is always written)")
    every: int = Field(1, ge=1, le=1_000_000, description="keep every k-th sample in the file "
                       "(metrics always use every sample)")


class WindowSpec(_Strict):
    name: Label = Field(description="window name (key in metrics.json)")
    start: Time = Field(description="window start [s] (inclusive)")
    end: Time = Field(description="window end [s] (inclusive)")


class MetricsSpec(_Strict):
    windows: list[WindowSpec] = Field(
        [], max_length=MAX_WINDOWS, description="time windows for the metrics; 'all' = "
        "[0, horizon] is always added first")


# --- the MuJoCo plant and contact (tvic.mujoco; extra tvic[mujoco]) -------------------

#: Largest number of [[contact]] tables.
MAX_CONTACTS = 16


class PlantSpec(_Strict):
    """Which physics integrates the plant: tvic's own RK4, or MuJoCo (``tvic mujoco``)."""

    engine: Literal["tvic", "mujoco"] = Field(
        "tvic", description="'tvic' (tvic's RK4 plant) or 'mujoco' (MuJoCo's, run with "
        "`tvic mujoco`; planar2r only, needs tvic[mujoco])")
    timestep: Optional[PosFloat] = Field(None, le=1.0, description="MuJoCo's step [s] "
                                         "(default simulation.dt); the control period is a "
                                         "whole multiple of it")
    integrator: Literal["rk4", "euler", "implicit", "implicitfast"] = Field(
        "rk4", description="MuJoCo's integrator")
    tip_radius: PosFloat = Field(0.02, le=1.0, description="radius of the sphere at the tip "
                                 "that touches the walls [m]")


class ContactSpec(_Strict):
    """A wall the tip touches, or a push on a link (MuJoCo plant only)."""

    type: Literal["wall", "push"] = Field(description="'wall' (a compliant box; the tip "
                                          "sphere collides with it) or 'push' (a force on a "
                                          "link)")
    point: Array = Field(description="wall: a point of its face, world frame [m] (2 or 3 "
                         "numbers); push: the point of the body pushed, in its frame [m]")
    normal: Optional[Array] = Field(None, description="wall: outward normal of the face "
                                    "(towards the arm), 2 or 3 numbers")
    t_on: Time = Field(0.0, description="wall: present on t > t_on [s] (0: from the start); "
                       "push: on (t_on, t_off]")
    t_off: Optional[Time] = Field(None, description="push: end of the push [s]")
    solref: list[float] = Field([0.02, 1.0], min_length=2, max_length=2, description=
                                "wall: MuJoCo's solref (timeconst [s], dampratio), or "
                                "(-stiffness [N/m], -damping [N s/m])")
    solimp: list[float] = Field([0.9, 0.95, 0.001, 0.5, 2.0], min_length=5, max_length=5,
                                description="wall: MuJoCo's solimp (d0, d_width, width [m], "
                                "midpoint, power)")
    friction: NonNegFloat = Field(0.0, description="wall: sliding friction coefficient (0: "
                                  "frictionless, the force along the normal only)")
    body: Optional[Annotated[str, Field(max_length=200)]] = Field(
        None, description="push: the body pushed ('link1', 'link2')")
    force: Optional[Array] = Field(None, description="push: the force, world frame [N] (2 or "
                                   "3 numbers)")


class ScenarioSpec(_Strict):
    """The whole file (sections are validated one by one so that all errors are reported)."""

    scenario: ScenarioInfo = Field(ScenarioInfo(), description="name, description, seed")
    robot: RobotSpec = Field(description="the plant")
    controllers: list[ControllerSpec] = Field(min_length=1, max_length=MAX_CONTROLLERS,
                                              description="the controllers to compare "
                                              "([[controllers]] tables with a 'type')")
    trajectory: ProfileSpec = Field(description="desired joint positions q_d(t) [rad]")
    stiffness: ProfileSpec = Field(description="target stiffness K(t) [Nm/rad], SPD at all t")
    damping: Optional[ProfileSpec] = Field(None, description="target damping D(t) [Nm s/rad], SPD "
                                           "(model_based controllers without damping_gamma)")
    load: Optional[ProfileSpec] = Field(None, description="external torque tau_e(t) [Nm] "
                                        "(default zero), plus sign = 1 or -1 (multiplies "
                                        "the profile; -1 is the opposite reading of (1))")
    initial: InitialSpec = Field(InitialSpec(), description="initial state")
    simulation: SimulationSpec = Field(description="time grid and integrator")
    chain: list[dict] = Field([], max_length=6, description="sensing and actuation elements "
                              "([[chain]] tables with a 'type': noise, quantization, delay, "
                              "rate_limit, saturation, packet_drop, and that element's fields; "
                              "all but saturation need control = 'sampled')")
    plant_effects: Optional[PlantEffectsSpec] = Field(None, description="friction and an "
                                                      "unmeasured disturbance of the plant")
    actuation: ActuationSpec = Field(ActuationSpec(), description="actuation limits")
    log: LogSpec = Field(LogSpec(), description="what signals.npz contains")
    metrics: MetricsSpec = Field(MetricsSpec(), description="metric windows")
    plant: PlantSpec = Field(PlantSpec(), description="the physics of the plant: tvic's RK4 "
                             "or MuJoCo (engine, timestep, integrator)")
    contact: list[ContactSpec] = Field([], max_length=MAX_CONTACTS, description="walls and "
                                       "pushes ([[contact]] tables with a 'type'; MuJoCo "
                                       "plant only)")


PlantEffectsSpec.model_rebuild()
SECTIONS = tuple(ScenarioSpec.model_fields)
