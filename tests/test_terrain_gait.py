"""Gait adaptation (robot.terrain_gait) on the real walking host, with the contacts chosen by the test.

The host (HostController under a HostSupervisor) walks a tripod without a simulator; the test
plays the load cells' detected contacts: early (the ground 3 cm above the plan where a foot
descends), late (the ground 2 cm below) and never (a hole deeper than the reach limit).
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np
import pytest

from gait.config import CycloidConfig, GaitConfig
from legs.errors import ConfigError
from robot.config import RobotConfig
from robot.frames import foot_world_from_leg
from robot.host import HostController
from robot.mission import Mission, MissionStep
from robot.supervisor import HostSupervisor
from robot.terrain_gait import LAND_BRAKE_MPS2, LAND_DECEL_MPS2, LAND_SPEED_MPS, TerrainAdaptConfig, TerrainAdaptiveHost
from robot.tick import HostStep, PlantState

DT = 5e-4
ROBOT = RobotConfig()


CFG = TerrainAdaptConfig(reach_speed_mps=0.2, reach_accel_mps2=100.0, feedback_1ps=0.0, hold_limit_s=0.0)
"""A fast reach (a short test; at full speed within 2 ms), no estimate feedback (the test's body
state is the plan's) and no hold of the gait phase (the plan's timing: the hold has its own tests
below)."""
GROUND = {0: -0.02, 2: -0.5, 4: 0.03}
"""Ground under the first tripod's feet (legs 0, 2, 4 swing from 0.2 s to 3.0 s) against the plan's (m):
leg 4 lands early, leg 0 late, leg 2 finds a hole deeper than the reach limit."""


def _walk(seconds: float, record: list | None = None, gait: GaitConfig | None = None,
          cfg: TerrainAdaptConfig = CFG, grounds: dict[int, float] = GROUND,
          wrap: Callable[[HostSupervisor], Any] | None = None) -> tuple[TerrainAdaptiveHost, np.ndarray]:
    """Walk with the played contacts; the stage and every foot's adapted world z per tick ``(ticks, n_legs)``.

    ``record`` (when given) gets every tick's host step and the contacts it was given; ``wrap`` (when
    given) wraps the supervisor in the stage the adaptation steps.
    """
    body = np.array([0.0, 0.0, ROBOT.standing_height_m(), 0.0, 0.0, 0.0])
    feet = np.array([foot_world_from_leg(ROBOT, i, body, ROBOT.leg.neutral_pose()) for i in range(ROBOT.n_legs)])
    host = HostController(ROBOT, gait or GaitConfig(), Mission([MissionStep(0.1, "walk", {"vx_mps": 0.0533})]))
    host.reset(0.0, body, feet)
    sup = HostSupervisor(host)
    stage = TerrainAdaptiveHost(sup if wrap is None else wrap(sup), ROBOT, DT, cfg)
    ground = feet[:, 2] + np.array([grounds.get(i, 0.0) for i in range(ROBOT.n_legs)])
    contacts = np.ones(ROBOT.n_legs, dtype=bool)
    out = []
    for k in range(int(round(seconds / DT))):
        state = PlantState(k * DT, contacts.copy(), body, np.zeros(6), np.full(ROBOT.n_legs, 1000.0))
        hs = stage.step(state)
        z = np.array([foot_world_from_leg(ROBOT, i, hs.body_ref, hs.targets[i].pose)[2] for i in range(ROBOT.n_legs)])
        out.append(z)
        if record is not None:
            record.append((hs, contacts.copy()))
        contacts = z <= ground + 1e-4          # the played load cells: a foot touches at its ground
    return stage, np.array(out)


_RECORDED: list = []


def _recorded_walk() -> tuple[TerrainAdaptiveHost, np.ndarray, list]:
    """One 3.7 s walk shared by the tests of this file (the host alone takes tens of seconds here)."""
    if not _RECORDED:
        rec: list = []
        stage, z = _walk(3.7, rec)
        _RECORDED.append((stage, z, rec))
    return _RECORDED[0]


def test_early_late_and_missed_touchdowns() -> None:
    stage, z, _ = _recorded_walk()
    z0 = z[0]
    assert stage.early_touchdowns == 1 and stage.late_touchdowns == 1 and stage.missed_steps == 1
    # early: the descent ended on the raised ground (the plan's stance height + 3 cm), never below it
    assert z[-1, 4] == pytest.approx(z0[4] + 0.03, abs=2e-3)
    assert stage.ground_m[4] == pytest.approx(0.03, abs=2e-3)
    # late: the foot reached down to the lower ground and stopped there
    assert z[-1, 0] == pytest.approx(z0[0] - 0.02, abs=2e-3)
    assert np.min(z[:, 0]) > z0[0] - 0.02 - 2e-3
    # missed: it reached to the limit below the ground it left, and holds there
    assert z[-1, 2] == pytest.approx(z0[2] - CFG.reach_limit_m, abs=2e-3)
    assert np.min(z[:, 2]) > z0[2] - CFG.reach_limit_m - 2e-3
    # the other tripod stayed on the plan's ground until its own lift-off (3.2 s)
    before = int(3.1 / DT)
    assert np.allclose(z[:before][:, [1, 3, 5]], z0[[1, 3, 5]], atol=1e-6)


def test_adaptation_settings_are_checked() -> None:
    with pytest.raises(ConfigError, match=r"follow_slope must be in \[0, 1\], got 2"):
        TerrainAdaptConfig(follow_slope=2)
    with pytest.raises(ConfigError, match=r"reach_limit_m must be a finite number >= 0, got -0.1"):
        TerrainAdaptConfig(reach_limit_m=-0.1)


def test_references_have_no_step_when_the_footholds_plane_moves() -> None:
    """Leg 4 lands 3 cm early while legs 0 and 2 descend: the plane through the footholds tilts in one
    tick, and the ground the other feet aim at, and the body, move to it without a step.

    The leg MPCs are dead-beat: a 1 mm step of a position reference in one 0.5 ms tick asks 2 m/s of
    the leg and saturates its thrusts (the cause of the QP fallbacks at touchdowns). Bound: the plan's
    own fastest foot (its arch, below 0.1 m/s) plus the late foot's reach (reach_speed_mps) and the
    trackers' speed (aim_speed_mps).
    """
    stage, z, rec = _recorded_walk()
    assert stage.early_touchdowns == 1
    dz = np.abs(np.diff(z, axis=0)) / DT
    assert np.max(dz) < 0.1 + CFG.reach_speed_mps + CFG.aim_speed_mps
    body = np.array([hs.body_ref for hs, _ in rec])
    dbody = np.abs(np.diff(body[:, 2])) / DT
    assert np.max(dbody) <= CFG.body_rate_mps * (1 + 1e-9)
    # the body's vertical reference velocity changes by at most body_accel_mps2 per second
    assert np.max(np.abs(np.diff(np.diff(body[:, 2])))) / DT**2 <= CFG.body_accel_mps2 * (1 + 1e-6)


def test_a_landed_foot_comes_to_rest_where_it_touched_and_takes_load_only_from_its_contact() -> None:
    stage, _, rec = _recorded_walk()
    xy = np.array([foot_world_from_leg(ROBOT, 4, hs.body_ref, hs.targets[4].pose)[:2] for hs, _ in rec])
    found_at = next(k for k, (hs, c) in enumerate(rec) if c[4] and k > int(1.0 / DT))
    # from its (early) touchdown the foot's reference comes to rest over the ground from the arch's speed
    # without a step of velocity (its change per tick within LAND_DECEL_MPS2's, 1e-9 for round-off) ...
    v = np.diff(xy, axis=0) / DT
    v0 = float(np.linalg.norm(v[found_at - 1]))
    assert v0 > 0.02                                # the arch still moved it over the ground (a real test)
    dv = np.linalg.norm(np.diff(v[found_at - 1:int(3.2 / DT)], axis=0), axis=1)
    assert np.max(dv) <= LAND_DECEL_MPS2 * DT * (1 + 1e-6) + 1e-9
    # ... within its stopping distance v0^2 / (2 a) (and a tick's travel), then to the next lift-off
    # (3.2 s: the other tripod swings then) it does not move: no drag of a locked wheel while the plan's
    # arch ends
    stop = found_at + int(math.ceil(v0 / LAND_DECEL_MPS2 / DT)) + 2
    assert np.linalg.norm(xy[stop] - xy[found_at]) <= v0 ** 2 / (2 * LAND_DECEL_MPS2) + v0 * DT
    held = xy[stop:int(3.2 / DT)]
    assert np.max(np.linalg.norm(held - held[0], axis=1)) < 1e-9
    # leg 0 lands late: during the plan's load transfer (2.9 - 3.0 s, the first tripod's touchdown)
    # and until its contact it carries no ground reaction; from the contact it takes it over LATE_LOAD_S
    w0 = [hs.targets[0].external_wrench_n for hs, _ in rec]
    contact0 = np.array([c[0] for _, c in rec])
    first = int(np.argmax(contact0[int(1.0 / DT):])) + int(1.0 / DT)
    loaded_before = [w for w in w0[int(1.0 / DT):first] if w is not None]
    assert all(np.allclose(w, 0.0) for w in loaded_before)
    after = np.array([np.linalg.norm(w0[first + k]) for k in range(int(0.1 / DT) + 1)])
    assert after[0] < 0.05 * after[-1] and np.all(np.diff(after) >= -1e-6 * after[-1])


# ---- holding the gait phase while a landing foot reaches
HOLD_CFG = TerrainAdaptConfig(reach_speed_mps=0.2, reach_accel_mps2=100.0, feedback_1ps=0.0, hold_limit_s=0.2,
                              hold_ramp_s=0.1)


def _hold_walk(grounds: dict[int, float]) -> tuple[TerrainAdaptiveHost, np.ndarray, list, np.ndarray]:
    """A 3.5 s walk with the hold on (through the first tripod's landing); also every tick's gait rate ``(ticks,)``."""
    rec: list = []
    rates: list[float] = []

    class Watch:
        """The supervisor, and the walk's gait rate after each of its steps."""

        def __init__(self, inner: HostSupervisor) -> None:
            self.inner, self.host = inner, inner.host

        def step(self, state: PlantState) -> HostStep:
            hs = self.inner.step(state)
            w = self.host.walking
            rates.append(1.0 if w is None else w.gait_rate)
            return hs

    stage, z = _walk(3.5, rec, None, HOLD_CFG, grounds, Watch)
    return stage, z, rec, np.array(rates)


def _unload_start(rec: list, leg: int) -> float:
    """Host time at which the plan starts unloading ``leg`` (its stance weight first below 1 after 2 s)."""
    k0 = int(2.0 / DT)
    return (k0 + next(k for k, (hs, _) in enumerate(rec[k0:]) if hs.stance_w[leg] < 1.0)) * DT


def test_a_late_foot_holds_the_gait_phase_until_its_contact() -> None:
    """Leg 0 lands 3 cm low (a 0.15 s reach at 0.2 m/s): the gait stands still from its landing until its contact,
    so the other tripod is unloaded and lifted that much later; the plan slows and starts without a jump.
    """
    stage, z, rec, rate = _hold_walk({0: -0.03})
    assert stage.late_touchdowns == 1 and stage.missed_steps == 0
    assert stage.phase_holds == 1 and stage.hold_timeouts == 0
    contact0 = np.array([c[0] for _, c in rec])
    found = int(np.argmax(contact0[int(2.0 / DT):])) + int(2.0 / DT)
    # the ramp (0.1 s) is over before the contact: the gait stood still, then runs again at full rate
    assert np.min(rate[:found]) == 0.0 and rate[-1] == 1.0
    held = stage.inner.host.walking.held_s
    # the reach lasts 0.15 s (3 cm at 0.2 m/s); held: about that (the ramps: half of each is held)
    assert 0.05 < held < 0.2
    assert stage.phase_held_s == pytest.approx(held, abs=2 * DT)
    # the other tripod (legs 1, 3, 5) is unloaded later by the time held than without the hold
    _, _, plain = _recorded_walk()
    for leg in (1, 3, 5):
        assert _unload_start(rec, leg) == pytest.approx(_unload_start(plain, leg) + held, abs=2 * DT)
    # no jump: the body's forward reference decelerates within the smoothstep's peak, 1.5 v / ramp (v below
    # the walk's 0.0533 m/s during the twist ramp), plus the numerical second difference's noise
    x = np.array([hs.body_ref[0] for hs, _ in rec])
    acc = np.abs(np.diff(x, 2)) / DT**2
    assert np.max(acc[int(0.3 / DT):]) < 1.5 * 0.0533 / HOLD_CFG.hold_ramp_s
    assert np.max(acc[int(0.3 / DT):]) > 0.0


def test_the_hold_is_bounded_then_the_step_is_missed() -> None:
    """Leg 0 finds a hole: the gait is held for hold_limit_s, then the step is missed and the gait goes on."""
    stage, z, rec, rate = _hold_walk({0: -0.5})
    assert stage.hold_timeouts == 1 and stage.missed_steps == 1 and stage.late_touchdowns == 0
    assert rate[-1] == 1.0
    held = stage.inner.host.walking.held_s
    # held for 0.2 s: the slowing ramp's gait time (half the ramp) is not held, the restarting one's is half held
    assert 0.15 < held < 0.25
    # the foot stopped reaching at the bound: 0.2 s at 0.2 m/s below the plan's ground, short of the reach limit
    z0 = z[0, 0]
    assert z[-1, 0] == pytest.approx(np.min(z[:, 0]), abs=1e-9)
    assert z0 - HOLD_CFG.reach_limit_m + 0.03 < z[-1, 0] < z0 - 0.03


# ---- a late foot's reach when the plan's descent pauses and goes on
class _ScriptedPlan:
    """A walking host whose plan is scripted: the body stands, every foot on its standing foothold, and
    leg 0 swings: up 3 mm over 0.1 s, down to 0.8 mm over its ground by 0.2 s, still there until 0.3 s,
    down again at 15 mm/s to 0.5 mm (0.3-0.32 s), then still (a held gait's plan: its descent pauses
    and creeps on). Leg 0 is in the air throughout (stance weight 0). The arch descends at most
    0.035 m/s, within the soft landing's LAND_SPEED_MPS: the foot follows the plan to its end (a faster
    scripted descent would leave it lagging behind, and its reach would begin later).
    """

    host = None

    def __init__(self) -> None:
        self.body = np.array([0.0, 0.0, ROBOT.standing_height_m(), 0.0, 0.0, 0.0])
        self.feet = np.array([foot_world_from_leg(ROBOT, i, self.body, ROBOT.leg.neutral_pose())
                              for i in range(ROBOT.n_legs)])

    @staticmethod
    def rel(t: float) -> float:
        if t < 0.1:
            return 0.003 * math.sin(0.5 * math.pi * t / 0.1) ** 2
        if t < 0.2:
            return 0.0008 + (0.003 - 0.0008) * math.cos(0.5 * math.pi * (t - 0.1) / 0.1) ** 2
        if t < 0.3:
            return 0.0008
        return max(0.0008 - 0.015 * (t - 0.3), 0.0005)

    def step(self, state: PlantState) -> HostStep:
        from legs.interfaces import LegReference
        from robot.frames import foot_leg_from_world

        feet = self.feet.copy()
        feet[0, 2] += self.rel(state.t_s)
        targets = tuple(LegReference(foot_leg_from_world(ROBOT, i, self.body, feet[i]))
                        for i in range(ROBOT.n_legs))
        stance_w = np.ones(ROBOT.n_legs)
        stance_w[0] = 0.0
        return HostStep(targets, None, "walking", self.body.copy(), stance_w)  # type: ignore[arg-type]


def test_a_late_reach_goes_on_without_a_step_while_the_plan_creeps() -> None:
    """Leg 0's plan ends its descent 0.8 mm over the ground with no contact: the foot reaches on down; the
    plan then descends a little more and stops again. The reach goes on throughout: paused, it resumed with
    a step (its own reach lowers the footholds' plane, so the aimed ground moved on meanwhile: 1.06 mm in
    one tick at step-down-10's 7.104 s, the leg saturated, 4 QP fallbacks), and every pause and restart
    stepped the foot's velocity by the reach speed. Bound on the foot's speed from the end of the arch (0.2 s) on: the
    plan's own (at most 15 mm/s, scripted) plus the reach's (reach_speed_mps) and the aim's (aim_speed_mps);
    with a reach resumed from the moved aim it steps 0.35 mm in one tick (0.70 m/s).
    """
    stage = TerrainAdaptiveHost(_ScriptedPlan(), ROBOT, DT, TerrainAdaptConfig(feedback_1ps=0.0, hold_limit_s=0.0))
    body = stage.inner.body
    z = []
    for k in range(int(round(0.5 / DT))):
        state = PlantState(k * DT, np.arange(ROBOT.n_legs) != 0, body, np.zeros(6), np.full(ROBOT.n_legs, 1000.0))
        hs = stage.step(state)
        z.append(foot_world_from_leg(ROBOT, 0, hs.body_ref, hs.targets[0].pose)[2])
    z = np.array(z)
    cfg = stage.config
    after = int(0.2 / DT)
    speed = np.abs(np.diff(z[after:])) / DT
    assert np.max(speed) <= 0.015 + cfg.reach_speed_mps + cfg.aim_speed_mps
    # and its velocity has no step: the reach ramps up (reach_accel_mps2), the aim is tracked (aim_accel_mps2);
    # checked where the scripted plan is still (its own velocity steps at 0.3 s and 0.32 s); 1e-6 m/s^2
    # of round-off in the second difference of world heights near 1 m
    accel = np.abs(np.diff(z, 2)) / DT**2
    for t0, t1 in ((0.2, 0.3), (0.32, 0.5)):
        assert np.max(accel[int(t0 / DT) + 1:int(t1 / DT) - 2]) <= cfg.reach_accel_mps2 + cfg.aim_accel_mps2 + 1e-6
    # the reach starts from rest: 5 ms after the plan's descent ended (0.2 s) the foot moves at most 5 ms of
    # both ramps (at full speed at once it would move at reach_speed_mps, 0.04 m/s)
    k5 = int(0.205 / DT)
    assert abs(z[k5 + 1] - z[k5]) / DT <= 0.005 * (cfg.reach_accel_mps2 + cfg.aim_accel_mps2) + 1e-6
    # the reach went on after the pause: the foot is below where it was when the plan paused
    pause_end = int(0.32 / DT)
    assert z[-1] < z[pause_end] - 0.5 * cfg.reach_speed_mps * (0.5 - 0.32)


def test_a_foot_lands_softly_below_the_highest_ground_found() -> None:
    """Leg 4 lands 3 cm early (2.35 s) on a 0.115 m arch (step-up-10's): legs 0 and 2 (the same tripod, still
    descending onto the plan's flat ground) then descend at most at LAND_SPEED_MPS from LAND_MARGIN_M above
    that highest foothold, where they may meet the ground; their reference velocity has no step (its change
    per tick within the braking's LAND_BRAKE_MPS2 plus the aim tracker's aim_accel_mps2).
    """
    cfg = TerrainAdaptConfig(feedback_1ps=0.0, hold_limit_s=0.0)
    assert cfg.reach_speed_mps <= LAND_SPEED_MPS
    stage, z = _walk(3.3, gait=GaitConfig(arch=CycloidConfig(height_m=0.115)), cfg=cfg, grounds={4: 0.03})
    assert stage.early_touchdowns == 1
    k2 = int(2.0 / DT)
    k4 = int(np.argmax(z[k2:, 4] <= z[0, 4] + 0.03 + 1e-4)) + k2     # leg 4 on its ground (the played contact)
    for leg in (0, 2):
        h = z[:, leg] - z[0, leg]                    # over the plan's flat ground (the test's ground)
        v = np.diff(h) / DT
        # (the played contact: within 0.1 mm of the ground, a tick's travel at LAND_SPEED_MPS)
        down = int(np.argmax(h[k4:] <= 1e-4 + LAND_SPEED_MPS * DT)) + k4
        assert down > k4 + int(0.1 / DT)            # it reached its ground after leg 4 (a real landing)
        # within 3.4 cm of the ground, from 30 ms after leg 4's touchdown (the braking from the arch's
        # speed, at most 0.11 m/s, takes 20 ms): LAND_SPEED_MPS, 1e-9 m/s of round-off; without it the
        # feet descend there at up to 0.10-0.11 m/s
        band = np.flatnonzero((h[1:] < 0.034) & (np.arange(1, len(h)) > k4 + int(0.03 / DT)))
        assert band.size > 0
        assert np.max(-v[band - 1]) <= LAND_SPEED_MPS * (1 + 1e-6) + 1e-9
        # no step up to its touchdown (where the ground stops it): 1e-6 m/s^2 of round-off in the second
        # difference of world heights near 1 m
        acc = np.abs(np.diff(v[k2:down - 1])) / DT
        assert np.max(acc) <= LAND_BRAKE_MPS2 + cfg.aim_accel_mps2 + 1e-6
