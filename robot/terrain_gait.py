"""Gait adaptation to the ground the feet find: a host stage around the walking host.

:class:`TerrainAdaptiveHost` wraps a host stage (:class:`robot.supervisor.HostSupervisor`) and
rewrites the leg references of each tick while the robot walks; it reads only what the plant
state gives the host (the estimated body pose, the contacts detected on the load cells):

- **Touchdown detection.** A swing foot past the apex of its arch that is detected in contact
  stops there, in height and over the ground (its locked wheel is not dragged by the rest of the
  plan's arch; over the ground its reference comes to rest from the arch's speed at
  ``LAND_DECEL_MPS2``, within a fraction of a millimetre, not in one tick): the ground it found (its
  height in the plan's frame) becomes its foothold, and
  the rest of the descent is dropped. A foot that reaches the end of its planned descent without
  contact (the plan's load transfer under way) keeps reaching down at ``reach_speed_mps`` (reached at
  ``reach_accel_mps2``, and not paused while the plan creeps on) until it finds the ground or has
  reached ``reach_limit_m`` below the ground it left: then the step is counted missed and the foot
  holds there.
- **Soft landing.** Below ``LAND_MARGIN_M`` above the highest ground a descending foot may meet (the aimed
  ground plus the footholds' spread about their plane, or the highest foothold found) its reference
  descends at most at ``LAND_SPEED_MPS``, braked onto it without a step; a late foot's reach begins once
  it has caught up with the plan.
- **Footholds that follow the ground.** In stance a foot stays on the ground it found; its next
  arch starts from there and is aimed at the ground height the other feet predict there (a plane
  through the found footholds).
- **Load transfer on detected contact.** A landing leg carries no ground reaction in its
  reference until its contact is detected, then takes it over ``LATE_LOAD_S`` (times the plan's
  own ramp); a leg the plan has loaded but that has not found the ground is sent none (its MPC
  treats it as swinging).
- **The gait waits for a late foot.** While a foot the plan is landing (its touchdown load
  transfer begun) has not been detected in contact (and has not missed its step), the walking
  host's gait phase is held (:meth:`robot.host_walking.WalkingMode.hold`: the gait clock slows to
  a stand over ``hold_ramp_s`` and starts again over as long once every landing foot has found the
  ground), so the plan does not unload and lift the other feet onto legs that would carry the body
  alone; on the held plan the foot reaches on down. A hold lasts at most ``hold_limit_s``; then the
  landing feet still in the air count their steps missed and the gait goes on.
- **No step in any reference.** The leg MPCs are nearly dead-beat: a 1 mm step of a position
  reference within one tick asks a leg for 2 m/s and saturates it. The ground a swing foot aims
  at (which moves whenever another foot finds the ground), a foot's offset from the plan's
  footprint and the body's offset from the plan move through critically damped trackers with
  bounded speed and acceleration; a landed foot takes over the plan's stance height where it
  stands.
- **Body height and attitude.** The body follows the ground: its height over the mean of the found
  footholds stays the standing height, and its roll and pitch follow the plane through them
  (``follow_slope``; docs/walking.md says why: on a 10 deg slope a level body would ask the front
  and rear legs for 0.28 m of stroke between them, more than the cylinders have with a swing
  arch on top). The estimate closes the loop: the difference between the intended and the
  estimated height and attitude is integrated (``feedback_1ps``) into the commanded body.

In wheel or standing modes the references pass through unchanged, but for what the adaptation added to
them when a walk hands over (the found ground, the estimate's correction, the body's raise): that
fades out at ``HANDOVER_MPS`` instead of stepping. The body's raise (``body_raise_m``) lifts the walk
in the legs' stroke; it is taken in from the walk's start and given back by that fade.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from gait.blends import quintic_step
from legs.errors import ConfigError
from legs.rotation import rpy_to_matrix
from robot.config import RobotConfig
from robot.frames import foot_leg_from_world, foot_world_from_leg
from robot.host_walking import WalkingMode
from robot.tick import HostStage, HostStep, PlantState

RISE_BLEND_M = 0.03
"""Height of the arch over which a rising foot's ground moves from the ground it left to the higher
ground it will land on (m): no step in the reference at lift-off."""
LATE_LOAD_S = 0.1
"""Time over which a foot that found the ground late takes its load (s): no step of ground reaction."""
EARLY_M = 0.005
"""A touchdown this far (m) or more above the plan's end of descent counts as early."""
DESCENT_END_M = 0.001
"""A foot whose plan has stopped descending within this height (m) of its planned ground has ended its
descent: without contact it reaches on down."""
HOLD_MARGIN_S = 0.05
"""Gait time (s) before the plan's touchdown at which a held gait stands still: half the plan's
touchdown load transfer (the other feet lift off at the touchdown and unload after it)."""
BODY_RAISE_MAX_M = 0.1
"""Largest ``body_raise_m`` (m): the standing feet then sit 0.1 m lower in their stroke, which keeps
0.13 m of it below them (a late foot reaches down up to ``reach_limit_m``, 0.12 m)."""
HANDOVER_MPS = 0.01
"""Rate (m/s) at which the offsets the adaptation left in the references fade once a walk hands over to
standing (or the wheels): the wheel mode's own pace for undoing its load-sharing lift (``straighten_lift_mps``).
A handed-over reference that stepped by them (the found ground, the estimate's height correction: millimetres)
drove the legs to their thrust limit (compound on the realistic sensors: 21 QP fallbacks at the hand-over)."""
HANDOVER_MIN_S = 0.5
"""Shortest fade of those offsets (s)."""
LAND_DECEL_MPS2 = 20.0
"""Deceleration (m/s^2) of an early-landed foot's reference over the ground, from the speed its arch had at
the touchdown to rest: 0.1 m/s (a touchdown mid-descent, the foot moving at twice the walk) stops in 5 ms
and 0.25 mm, about as fast as the ground's friction stops the locked wheel. Stopped in one tick, the
reference's velocity stepped by 0.1 m/s and the dead-beat leg met it at its thrust limit (step-up-5 9.40 s,
slope-up 9.36 s: 1500 N); at 5 m/s^2 (20 ms, 1 mm) the reference pushed the wheel the friction had
stopped (slope-up: 1500 N, against 1152 N at 20 m/s^2)."""
LAND_SPEED_MPS = 0.07
"""Fastest descent (m/s) of a swing foot below the highest ground it may meet: ``LAND_MARGIN_M`` above the
higher of the aimed ground plus the footholds' spread about their plane, and the highest foothold found.
At the arch's own speed (0.13-0.16 m/s there) a foot landing on a step's top the other feet had found hit
its locked wheel into it (3-4 kN for a tick, the platform kicked to 0.45 rad/s in pitch) and the leg met it
at its thrust limit (step-up-10 9.27 s: 1500 N; 1309 N with this)."""
LAND_MARGIN_M = 0.005
"""Height (m) above that ground from which a descending foot lands at ``LAND_SPEED_MPS``: the estimate's
height error (within 3 mm, docs/sensors.md) and a margin."""
LAND_BRAKE_MPS2 = 2.0
"""Deceleration (m/s^2) of a descending foot's reference to ``LAND_SPEED_MPS`` above that band, and onto the
plan's height when it lags behind it (40 N on a 20 kg foot)."""
LAG_M = 1e-6
"""A soft-landing foot this far (m) above the plan's height lags behind it: its reach for the ground waits
until it has descended onto the plan (the braking onto it ends within 2 LAND_BRAKE_MPS2 dt^2, 0.5 um)."""
HELD_DESCENT_MPS = 1e-3
"""While the gait is held, a plan descending slower than this (m/s) has ended its descent (a landing
foot's plan then creeps by the smoother's settling only): without contact the foot reaches on down."""


def _track(x: np.ndarray, v: np.ndarray, target: np.ndarray, omega_rps: float, accel_mps2: float | np.ndarray,
           speed_mps: float | np.ndarray, dt: float) -> None:
    """One tick of a critically damped tracker of ``target``, its acceleration and speed bounded (in place).

    The ground a swing foot aims at moves whenever another foot finds the ground (the plane through the
    footholds changes in one tick); tracked, it moves the foot's reference without a step in position
    or velocity.
    """
    a = np.clip(omega_rps * omega_rps * (target - x) - 2.0 * omega_rps * v, -accel_mps2, accel_mps2)
    v += a * dt
    np.clip(v, -speed_mps, speed_mps, out=v)
    x += v * dt


@dataclass(frozen=True)
class TerrainAdaptConfig:
    """Settings of :class:`TerrainAdaptiveHost`."""

    reach_speed_mps: float = 0.04
    """Speed at which a late foot keeps reaching down for the ground (m/s)."""
    reach_accel_mps2: float = 1.0
    """Acceleration of a late foot's reach up to ``reach_speed_mps`` (m/s^2; 40 ms to 0.04 m/s, 0.8 mm): a
    reach begun at full speed steps the foot's reference velocity."""
    reach_limit_m: float = 0.12
    """How far below the ground it left a foot may reach before the step is missed (m)."""
    follow_slope: float = 1.0
    """Fraction of the footholds' plane the body's roll and pitch follow (0: level, 1: parallel)."""
    body_rate_mps: float = 0.015
    """Largest rate of the body's height correction (m/s); its attitude follows at the same pace
    over the hip span."""
    body_accel_mps2: float = 0.05
    """Largest acceleration of the body's height correction (m/s^2; the attitude's likewise over the hip
    span): 20 N on the 400 kg payload."""
    body_omega_rps: float = 4.0
    """Natural frequency of the critically damped tracker that moves the body to the footholds' plane (rad/s)."""
    feedback_1ps: float = 0.5
    """Integral gain on the intended-minus-estimated body height and attitude (1/s)."""
    feedback_limit_m: float = 0.03
    """Bound of the integrated height correction (m); the attitude's is this over 1 m (rad)."""
    body_raise_m: float = 0.0
    """Height the body walks above the standing height while it walks (m, 0 to ``BODY_RAISE_MAX_M``).

    The standing pose sits high in the legs' stroke: from it a foot rises 0.13-0.14 m before an
    actuator closes to its 0.85 m minimum, and reaches 0.23-0.26 m down before one opens to 1.25 m
    (legs.kinematics workspace, the foot level). A walk over a 10 cm step swings its arch from the step's
    top while the body is still half a step lower, and needs more of the upward stroke: raising the body
    by this much moves every foot that much down its stroke (the thrusts change by under 0.2 %: the
    cylinders' angles barely change). It is taken in from the walk's start along a quintic over
    ``body_raise_s``, and given back once the walk has handed over to standing (the hand-over's fade,
    ``HANDOVER_MPS``): lowered during a stop's last steps, the body moved while feet landed and took the
    stroke of those still swinging (obstacle: 1500 N and a fallback at the stop's first landing, then
    leg 2 closed an actuator to 0.8499 m at 63.7 s)."""
    body_raise_s: float = 2.5
    """Time over which the raise is taken in from the walk's start (s, > 0), along a quintic step: 2.5 s
    ends it before the first touchdown of the 3 s arch (a body still rising when the first feet land and
    take their load made their contacts chatter: step-up-10, 22 QP fallbacks against 10 with the raise
    done before). 6 cm over 2.5 s peaks at 0.045 m/s and 0.055 m/s^2 (46 N on the robot at 400 kg)."""
    keep_out_x_m: tuple[tuple[float, float], ...] = ()
    """Bands ``[x0_m, x1_m]`` of world x (across the whole width) where no foothold may fall: an obstacle
    marked ahead, its footprint widened by the wheel's reach at its height and a margin (the host is told
    where it is; it does not sense it). Handed to the walk's foot planner at the walk's start
    (:meth:`gait.footholds.FootPlanner.set_keep_out`): a foothold inside a band moves to its nearer end,
    and the step after it goes over the band."""
    aim_omega_rps: float = 20.0
    """Natural frequency of the critically damped tracker that moves a swing foot's aimed ground, and a
    foot's offset from the plan's footprint, to a new value (rad/s): 0.1 s of lag, no step."""
    aim_accel_mps2: float = 1.0
    """Largest acceleration of that tracker (m/s^2): a 20 kg foot asks 20 N of it."""
    aim_speed_mps: float = 0.05
    """Largest speed of that tracker (m/s), below the plan's own descent speed."""
    hold_limit_s: float = 3.0
    """Longest hold of the gait phase while a landing foot reaches (s; 0: never hold): the time a foot
    takes to reach ``reach_limit_m`` at ``reach_speed_mps``. Past it the reaching feet's steps are
    counted missed and the gait goes on."""
    hold_ramp_s: float = 0.4
    """Time over which the gait clock slows to a stand, and starts again (s; a smoothstep of its rate).
    The feet's smoother limits jerk to 4 m/s^3; the ramp asks 6 v / ramp^2 of the stance feet (v: the
    walking speed), 2 m/s^3 at 0.053 m/s and 0.4 s, so the smoothed feet follow the plan's body. The
    clock advances half the ramp while it slows: a hold begins that much (plus HOLD_MARGIN_S) before
    the plan's touchdown, and the gait stands still before the other feet's lift-off."""

    def __post_init__(self) -> None:
        try:
            bands = tuple((float(a), float(b)) for a, b in self.keep_out_x_m)
        except (TypeError, ValueError):
            bands = ()
        if (len(bands) != len(self.keep_out_x_m)
                or not all(math.isfinite(a) and math.isfinite(b) and a < b for a, b in bands)):
            raise ConfigError(f"terrain adaptation keep_out_x_m must be [x0_m, x1_m] pairs of finite numbers with "
                              f"x0_m < x1_m, got {self.keep_out_x_m!r}")
        object.__setattr__(self, "keep_out_x_m", bands)
        if not (isinstance(self.body_raise_s, (int, float)) and math.isfinite(self.body_raise_s)
                and self.body_raise_s > 0.0):
            raise ConfigError(f"terrain adaptation body_raise_s must be a finite time > 0 s, got {self.body_raise_s!r}")
        r = self.body_raise_m
        if not isinstance(r, (int, float)) or isinstance(r, bool) or not 0.0 <= r <= BODY_RAISE_MAX_M:
            raise ConfigError(f"terrain adaptation body_raise_m must be a number in [0, {BODY_RAISE_MAX_M}] m, "
                              f"got {r!r}")
        for name in ("reach_speed_mps", "reach_accel_mps2", "reach_limit_m", "follow_slope", "body_rate_mps",
                     "feedback_1ps", "feedback_limit_m", "body_raise_m", "body_accel_mps2", "body_omega_rps",
                     "aim_omega_rps", "aim_accel_mps2", "aim_speed_mps", "hold_limit_s", "hold_ramp_s"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"terrain adaptation {name} must be a finite number >= 0, got {v!r}")
        if self.hold_ramp_s <= 0.0:
            raise ConfigError(f"terrain adaptation hold_ramp_s must be > 0 s, got {self.hold_ramp_s!r}")
        if self.follow_slope > 1.0:
            raise ConfigError(f"terrain adaptation follow_slope must be in [0, 1], got {self.follow_slope!r}")


class TerrainAdaptiveHost:
    """A :class:`robot.tick.HostStage` that adapts the walking host's references to the ground.

    Args:
        inner: the host stage (its ``step`` answers a :class:`robot.tick.HostStep`).
        robot: the robot model.
        sample_time_s: the tick (s).
        config: the settings.
    """

    def __init__(self, inner: HostStage, robot: RobotConfig, sample_time_s: float,
                 config: TerrainAdaptConfig | None = None) -> None:
        self.inner = inner
        self.robot = robot
        self.dt = float(sample_time_s)
        self.config = config or TerrainAdaptConfig()
        n = int(robot.n_legs)
        self.n_legs = n
        self.ground_m = np.zeros(n)
        """Ground height each foot stands on (or left from), in the plan's frame ``(n_legs,)`` (m)."""
        self.found = np.zeros(n, dtype=bool)
        """The foot is on the ground it found (False: in the air or still reaching) ``(n_legs,)``."""
        self.missed_steps = 0
        """Steps whose foot reached ``reach_limit_m`` without finding the ground."""
        self.early_touchdowns = 0
        """Swing feet that found the ground before the end of their descent."""
        self.late_touchdowns = 0
        """Feet that found the ground only after reaching more than ``DESCENT_END_M`` below the ground they aimed at."""
        self._swing_target = np.zeros(n)
        self._found_t = np.full(n, -math.inf)
        self._lift_ground = np.zeros(n)
        self._apex = np.full(n, math.nan)
        self._reach = np.zeros(n)
        self._reach_v = np.zeros(n)               # the reach's speed (m/s), ramped up at reach_accel_mps2
        self._prev_plan_z = np.full(n, math.nan)
        self._in_swing = np.zeros(n, dtype=bool)
        self._late = np.zeros(n, dtype=bool)
        self._missed = np.zeros(n, dtype=bool)
        self._aim = np.zeros(n)                   # the tracked ground a swing foot aims at (plan frame, m)
        self._aim_v = np.zeros(n)
        self._xy_off = np.zeros((n, 2))           # the foot's world xy offset from the plan's (m)
        self._xy_off_v = np.zeros((n, 2))
        self._body = np.zeros(3)                  # the body's offset from the plan: height (m), roll, pitch (rad)
        self._body_v = np.zeros(3)
        self._fb = np.zeros(3)                    # height (m), roll, pitch (rad)
        self._touch_xy = np.zeros((n, 2))         # world xy where a foot touched down (m)
        self._foot_xy = np.zeros((n, 2))          # world xy of each foot's last reference (m)
        self._foot_xy_prev = np.zeros((n, 2))     # and of the one before (m)
        self._soft_plan = np.full(n, math.nan)   # a descending foot's unslowed height of the last tick (world, m)
        self._soft_v = np.zeros(n)                # and its commanded downward speed (m/s)
        self._land_v = np.zeros((n, 2))           # an early-landed foot's reference velocity over the ground (m/s)
        self._prev_leg: np.ndarray | None = None
        self.phase_held_s = 0.0
        """Host time the gait phase stood still while landing feet reached (s; the hold's ramps in part)."""
        self.phase_holds = 0
        """Holds of the gait phase (load transfers that waited for a late foot)."""
        self.hold_timeouts = 0
        """Holds ended by ``hold_limit_s`` (their reaching feet's steps counted missed)."""
        self._hold_t0: float | None = None        # host time the current hold began (None: not holding)
        self._raise_from = (0.0, 0.0, 0.0)        # the raise's blend: start time (s), from and to height (m)
        self._carry: tuple[float, np.ndarray, float, np.ndarray] | None = None
        """Offsets a walk left in the references: start (s), per leg ``(n, 6)``, fade time (s), body ``(6,)``.
        A walk started again before they are gone drops what is left (its own adaptation starts afresh)."""
        self._prev_body = np.zeros(6)             # the last walking tick's body reference
        self.active = False
        """The last tick was adapted (walking)."""

    # ---- the plane through the footholds
    def _plane(self, feet_xy: np.ndarray) -> tuple[float, float, float]:
        """Least-squares ground plane z = c + a x + b y through every foot's latest foothold (plan frame).

        A foot in the air counts with the ground it left until it finds its next one, so the plane
        moves only at touchdowns.
        """
        a_mat = np.column_stack([np.ones(self.n_legs), feet_xy[:, 0], feet_xy[:, 1]])
        sol, *_ = np.linalg.lstsq(a_mat, self.ground_m, rcond=None)
        return float(sol[0]), float(sol[1]), float(sol[2])

    def step(self, state: PlantState) -> HostStep:
        """The inner host's step, its references adapted while walking."""
        hs = self.inner.step(state)
        if hs.mode != "walking":
            if self.active and self._prev_leg is not None:
                # the walk handed over: what the adaptation added to the references (the found ground, the
                # estimate's correction, what is left of the raise) fades out from here, without a step
                delta = self._prev_leg - np.array([np.asarray(r.pose, dtype=float) for r in hs.targets])
                span = float(np.max(np.abs(delta[:, :3])))
                body_delta = self._prev_body - np.asarray(hs.body_ref, dtype=float)
                self._carry = (state.t_s, delta, max(HANDOVER_MIN_S, span / HANDOVER_MPS), body_delta)
            self.active = False
            self._prev_leg = None
            self._hold_t0 = None
            return self._carried(state.t_s, hs)
        cfg, dt, n, robot = self.config, self.dt, self.n_legs, self.robot
        body_plan = np.asarray(hs.body_ref, dtype=float)
        plan_world = np.array([foot_world_from_leg(robot, i, body_plan, hs.targets[i].pose) for i in range(n)])
        plan_z = plan_world[:, 2]
        # a foot is landed in the plan once it carries its full share (the touchdown load transfer over)
        stance_plan = np.asarray(hs.stance_w) >= 1.0
        contacts = np.asarray(state.contacts, dtype=bool)
        # the plan's flat stance height of each foot: where it stands when loaded
        if not self.active:
            self._raise_from = (state.t_s, 0.0, cfg.body_raise_m)
            walking_mode = self._walking()
            if walking_mode is not None and cfg.keep_out_x_m:
                o = walking_mode.state.origin
                walking_mode.state.planner.set_keep_out(cfg.keep_out_x_m, (o[0], o[1], o[5]))
            self._stance_z = plan_z.copy()
            self._prev_plan_z = plan_z.copy()
            self.found[:] = True
            self._in_swing[:] = False
        walking = self._walking()
        # while the gait is held the smoother settles onto the stopped plan (micrometres, ever slower):
        # no descent unless faster than HELD_DESCENT_MPS
        creep = 1e-9 if walking is None or walking.gait_rate == 1.0 else HELD_DESCENT_MPS * dt
        descending = plan_z < self._prev_plan_z - creep
        # ground height predicted under every foot by the plane through the found footholds
        c0, ax, by = self._plane(plan_world[:, :2])
        predicted = c0 + ax * plan_world[:, 0] + by * plan_world[:, 1]
        aim_now = np.array([self._aim_ground(i, predicted) for i in range(n)])
        # the footholds' spread about that plane: how far off its prediction the ground may be
        spread = float(np.max(np.abs(self.ground_m - (c0 + ax * plan_world[:, 0] + by * plan_world[:, 1]))))
        highest = float(np.max(self.ground_m))
        _track(self._aim, self._aim_v, aim_now, cfg.aim_omega_rps, cfg.aim_accel_mps2, cfg.aim_speed_mps, dt)
        target_z = np.empty(n)
        for i in range(n):
            rel = plan_z[i] - self._stance_z[i]              # the plan's height above its flat ground
            target_z_prev = self._swing_target[i]
            if not stance_plan[i]:
                if not self._in_swing[i]:                    # lift-off
                    self._in_swing[i], self.found[i], self._late[i], self._missed[i] = True, False, False, False
                    self._reach[i] = 0.0
                    self._reach_v[i] = 0.0
                    self._lift_ground[i] = self.ground_m[i]
                    self._apex[i] = math.nan
                    self._aim[i] = self._aim_ground(i, predicted)
                    self._aim_v[i] = 0.0
                    self._soft_plan[i] = math.nan
                    self._soft_v[i] = 0.0
                lift = self._lift_ground[i]
                aim = float(self._aim[i])
                top = max(lift, aim)
                if not descending[i] and not math.isfinite(self._apex[i]):
                    # rise over the higher of the two grounds, reached over the arch's first RISE_BLEND_M
                    x = min(max(rel / RISE_BLEND_M, 0.0), 1.0)
                    ground = lift + (top - lift) * x * x * (3.0 - 2.0 * x)
                else:
                    # past the apex: descend onto the aimed ground (the plan's end of descent included,
                    # while it hands the load over)
                    if not math.isfinite(self._apex[i]):
                        self._apex[i] = max(rel, 1e-6)
                    ground = aim + (top - aim) * min(max(rel / self._apex[i], 0.0), 1.0)
                    # a foot whose soft landing still lags behind the plan descends onto it first
                    lagging = target_z_prev > self._stance_z[i] + ground + rel + LAG_M
                    reaching = self._late[i] or (not descending[i] and rel < DESCENT_END_M and not lagging)
                    if reaching and not self.found[i] and not self._missed[i]:
                        # the plan's descent is over and the foot has not found the ground: reach on down.
                        # Once reaching it goes on while the plan creeps down again (a held gait's plan
                        # settles ever slower, in and out of HELD_DESCENT_MPS): a reach paused and
                        # resumed would step the foot's reference velocity by the reach speed each time
                        self._late[i] = True
                        self._advance_reach(i)
                        floor = self._lift_ground[i] - cfg.reach_limit_m
                        ground = max(aim - self._reach[i], floor)
                        if ground <= floor:
                            self._missed[i] = True
                            self.missed_steps += 1
                        self.ground_m[i] = ground
                    elif self._late[i]:
                        ground = self.ground_m[i]                # found or missed: the reach is over
                z = self._stance_z[i] + ground + rel
                if math.isfinite(self._apex[i]) and not self.found[i] and not self._late[i]:
                    z = self._soft_landing(i, z, self._stance_z[i] + max(aim + spread, highest) + LAND_MARGIN_M)
                if self.found[i]:
                    z = self._stance_z[i] + self.ground_m[i]
                elif contacts[i] and math.isfinite(self._apex[i]):
                    self.found[i] = True                     # a touchdown: the foot stays where it is
                    self.early_touchdowns += int(rel > EARLY_M)
                    self._found_t[i] = state.t_s
                    self.ground_m[i] = self._swing_target[i] - self._stance_z[i]
                    self.late_touchdowns += int(self._late[i] and self.ground_m[i] < self._aim[i] - DESCENT_END_M)
                    z = self._swing_target[i]
                    self._touch_xy[i] = self._foot_xy[i]
                    self._land_v[i] = (self._foot_xy[i] - self._foot_xy_prev[i]) / dt
                if self.found[i]:
                    # landed before the plan: the foot comes to rest where it touched (from the arch's speed over
                    # the ground, at LAND_DECEL_MPS2) while the plan's arch ends
                    speed = float(np.hypot(*self._land_v[i]))
                    if speed > 0.0:
                        self._land_v[i] *= max(speed - LAND_DECEL_MPS2 * dt, 0.0) / speed
                        self._touch_xy[i] += self._land_v[i] * dt
                    self._xy_off[i] = self._touch_xy[i] - plan_world[i, :2]
                    self._xy_off_v[i] = 0.0
                else:
                    # in the air: the offset left from the last stance returns to the plan's footprint
                    _track(self._xy_off[i], self._xy_off_v[i], np.zeros(2), cfg.aim_omega_rps,
                           cfg.aim_accel_mps2, cfg.aim_speed_mps, dt)
                target_z[i] = z
            else:
                if self._in_swing[i] and self.found[i]:
                    # landed: the plan's stance height from here on, without a step in the reference
                    self.ground_m[i] = target_z_prev - self._stance_z[i] - rel
                if self._in_swing[i] and not self.found[i]:
                    # the plan has landed this foot: it reaches on down until it finds the ground
                    if contacts[i]:
                        self.found[i] = True
                        self._found_t[i] = state.t_s
                        self.ground_m[i] = self._swing_target[i] - self._stance_z[i] - rel
                        self.late_touchdowns += int(self._late[i] and self.ground_m[i] < self._aim[i] - DESCENT_END_M)
                    elif not self._missed[i] and not (
                            target_z_prev > self._stance_z[i] + float(self._aim[i]) + rel + LAG_M):
                        self._late[i] = True
                        self._advance_reach(i)
                        floor = self._lift_ground[i] - cfg.reach_limit_m
                        g = max(float(self._aim[i]) - self._reach[i], floor)
                        if g <= floor:
                            self._missed[i] = True
                            self.missed_steps += 1
                        self.ground_m[i] = g
                z = self._stance_z[i] + self.ground_m[i] + rel
                if self._in_swing[i] and not self.found[i] and not self._late[i]:
                    # still descending onto the aimed ground (softly), behind the plan's landing
                    aim = float(self._aim[i])
                    z = self._soft_landing(i, self._stance_z[i] + aim + rel,
                                           self._stance_z[i] + max(aim + spread, highest) + LAND_MARGIN_M)
                if self.found[i] or self._missed[i]:
                    self._in_swing[i] = False
                target_z[i] = z
            self._swing_target[i] = target_z[i]
        self._prev_plan_z = plan_z
        self._hold_gait(state.t_s, np.asarray(hs.stance_w))
        # the body follows the footholds: height over their mean, attitude along their plane
        c0, ax, by = self._plane(plan_world[:, :2])
        want_dz = float(np.mean(self.ground_m))
        want_tilt = cfg.follow_slope * np.array([math.atan(by), -math.atan(ax)])   # roll, pitch
        # tracked with bounded speed and acceleration: a touchdown moves the footholds' plane in one tick,
        # a step of the body's reference velocity would jolt every leg (the leg MPCs are dead-beat)
        span = max(float(np.max(np.linalg.norm(robot.hips_m()[:, :2], axis=1))), 1e-6)
        scale = np.array([1.0, 1.0 / span, 1.0 / span])
        _track(self._body, self._body_v, np.array([want_dz, want_tilt[0], want_tilt[1]]), cfg.body_omega_rps,
               cfg.body_accel_mps2 * scale, cfg.body_rate_mps * scale, dt)
        body_int = body_plan.copy()
        body_int[2] += self._body[0] + self._raise(state.t_s)
        body_int[3:5] += self._body[1:]
        # the estimate closes the loop on height and attitude
        est = np.asarray(state.body_pose, dtype=float)
        err = np.array([body_int[2] - est[2], body_int[3] - est[3], body_int[4] - est[4]])
        lim = np.array([cfg.feedback_limit_m, cfg.feedback_limit_m, cfg.feedback_limit_m])
        self._fb = np.clip(self._fb + cfg.feedback_1ps * err * dt, -lim, lim)
        body_cmd = body_int.copy()
        body_cmd[2] += self._fb[0]
        body_cmd[3:5] += self._fb[1:]
        r_rel = rpy_to_matrix(*body_cmd[3:]).T @ rpy_to_matrix(*body_plan[3:])
        reaching = stance_plan & self._in_swing & ~self.found
        targets = []
        legs_now = np.empty((n, 6))
        for i in range(n):
            world = plan_world[i].copy()
            world[:2] += self._xy_off[i]
            world[2] = target_z[i]
            self._foot_xy_prev[i] = self._foot_xy[i]
            self._foot_xy[i] = world[:2]
            leg = foot_leg_from_world(robot, i, body_cmd, world)
            legs_now[i] = leg
            ref = hs.targets[i]
            rate = np.array(ref.pose_rate, dtype=float)
            if self._prev_leg is not None:
                rate[:3] = (leg[:3] - self._prev_leg[i, :3]) / dt
            wrench = ref.external_wrench_n
            if wrench is not None:
                if reaching[i]:
                    wrench = None                           # landed in the plan, not on the ground: no reaction
                else:
                    # a foot takes its share over LATE_LOAD_S from the tick it found the ground, and none
                    # before (the plan's touchdown ramp scales it too: an early foot follows the plan's)
                    landing = self._in_swing[i] and math.isfinite(self._apex[i]) and not self.found[i]
                    share = 0.0 if landing else min(1.0, (state.t_s - self._found_t[i]) / LATE_LOAD_S)
                    w = np.asarray(wrench, dtype=float) * share
                    r_h = robot.hip_rotation(i)
                    rot = r_h.T @ r_rel @ r_h                # the plan's leg frame to the adapted one
                    wrench = np.concatenate([rot @ w[:3], rot @ w[3:]])
            targets.append(replace(ref, pose=leg, pose_rate=rate, external_wrench_n=wrench))
        self._prev_leg = legs_now
        self._prev_body = body_int
        self.active = True
        stance_w = np.where(reaching, 0.0, np.asarray(hs.stance_w))
        return HostStep(tuple(targets), hs.wheels, hs.mode, body_int, stance_w)

    def _carried(self, t_s: float, hs: HostStep) -> HostStep:
        """``hs`` with the references' offsets left at the end of a walk, fading out (quintic, in place of a step)."""
        if self._carry is None:
            return hs
        t0, delta, span_s, body_delta = self._carry
        x = (t_s - t0) / span_s
        if x >= 1.0:
            self._carry = None
            return hs
        q, dq, _ = quintic_step(x)
        targets = tuple(replace(ref, pose=np.asarray(ref.pose, dtype=float) + (1.0 - q) * delta[i],
                                pose_rate=np.asarray(ref.pose_rate, dtype=float) - dq / span_s * delta[i])
                        for i, ref in enumerate(hs.targets))
        body = np.asarray(hs.body_ref, dtype=float) + (1.0 - q) * body_delta
        return HostStep(targets, hs.wheels, hs.mode, body, hs.stance_w)

    def _raise(self, t_s: float) -> float:
        """The body's raise at ``t_s`` (m): taken in from the walk's start (quintic); the hand-over gives it back."""
        t0, h0, h1 = self._raise_from
        return self._raise_at(t_s, t0, h0, h1)

    def _raise_at(self, t_s: float, t0: float, h0: float, h1: float) -> float:
        x, _, _ = quintic_step(min(max((t_s - t0) / self.config.body_raise_s, 0.0), 1.0))
        return h0 + (h1 - h0) * x

    def _walking(self) -> "WalkingMode | None":
        host = getattr(self.inner, "host", None)
        return None if host is None else host.walking

    def _hold_gait(self, t_s: float, plan_w: np.ndarray) -> None:
        """Hold the gait phase from the next tick on while a landing foot has not found the ground (bounded).

        A landing foot: past its apex, not in contact, not missed, and due: the plan is loading it or
        its touchdown is within half the ramp plus HOLD_MARGIN_S of gait time. The clock slows over
        ``hold_ramp_s`` (advancing half of it), so it stands still HOLD_MARGIN_S before the touchdown,
        before the other feet's lift-off and unloading; the foot, on the held plan, then reaches on
        down until its contact is detected.
        """
        walking = self._walking()
        if walking is None:
            return
        self.phase_held_s += self.dt * (1.0 - walking.gait_rate)
        cfg = self.config
        due = (plan_w > 0.0) | (walking.until_touchdown_s(t_s) <= 0.5 * cfg.hold_ramp_s + HOLD_MARGIN_S)
        landing = self._in_swing & np.isfinite(self._apex) & ~self.found & ~self._missed & due
        hold = bool(np.any(landing)) and cfg.hold_limit_s > 0.0
        if hold and self._hold_t0 is None:
            self._hold_t0 = t_s
            self.phase_holds += 1
        if hold and t_s - self._hold_t0 >= cfg.hold_limit_s:
            # held long enough: these steps are missed (each foot holds where it reached), the gait goes on
            self._missed |= landing
            self.missed_steps += int(np.count_nonzero(landing))
            self.hold_timeouts += 1
            hold = False
        if not hold:
            self._hold_t0 = None
        walking.hold(hold, cfg.hold_ramp_s)

    def _advance_reach(self, i: int) -> None:
        """One tick of a late foot's reach: its speed ramps up to ``reach_speed_mps`` at ``reach_accel_mps2``.

        The reach starts where the plan's descent has ended (at rest): started at full speed it would step
        the foot's reference velocity by reach_speed_mps in one tick, which the leg's position loop
        previews over the MPC's horizon (5 times that at its end) and its thrusts meet at their rate bound.
        """
        cfg = self.config
        self._reach_v[i] = min(self._reach_v[i] + cfg.reach_accel_mps2 * self.dt, cfg.reach_speed_mps)
        self._reach[i] += self._reach_v[i] * self.dt

    def _soft_landing(self, i: int, z: float, band_top: float) -> float:
        """A descending foot's height ``z`` (world, m) slowed to ``LAND_SPEED_MPS`` below ``band_top``.

        Its downward speed is bounded by what braking at ``LAND_BRAKE_MPS2`` from there leaves: the
        land speed within the band, more above it, and the plan's own speed plus what braking onto the
        plan leaves when the foot lags behind it (no step of velocity when it rejoins the plan, or when
        the plan stops at the end of its descent). Never below the plan's height.
        """
        prev = float(self._swing_target[i])
        plan_prev = self._soft_plan[i]
        self._soft_plan[i] = z
        v_plan = max((plan_prev - z) / self.dt, 0.0) if math.isfinite(plan_prev) else 0.0
        two_a = 2.0 * LAND_BRAKE_MPS2
        v_max = min(math.sqrt(LAND_SPEED_MPS ** 2 + two_a * max(prev - band_top, 0.0)),
                    math.sqrt(v_plan ** 2 + two_a * max(prev - z, 0.0)))
        # the allowed speed falls no faster than the braking's (the band's top rises when a foot finds
        # higher ground, possibly above a foot already descending through it)
        v_max = max(v_max, self._soft_v[i] - LAND_BRAKE_MPS2 * self.dt)
        out = max(z, prev - v_max * self.dt)
        self._soft_v[i] = (prev - out) / self.dt
        return out

    def _aim_ground(self, i: int, predicted: np.ndarray) -> float:
        return float(max(predicted[i], self._lift_ground[i] - self.config.reach_limit_m))

    def figures(self) -> dict[str, int | float]:
        """Touchdown counts of the run."""
        return {"early_touchdowns": int(self.early_touchdowns), "late_touchdowns": int(self.late_touchdowns),
                "missed_steps": int(self.missed_steps), "phase_holds": int(self.phase_holds),
                "phase_held_s": round(float(self.phase_held_s), 4), "hold_timeouts": int(self.hold_timeouts)}


__all__ = ["TerrainAdaptConfig", "TerrainAdaptiveHost"]
