"""The one PyBullet client: bodies, stepping, wheel control, contacts and energy integration.

A World owns one PyBullet client (DIRECT unless `gui=True`) and passes its id to every call, so
several worlds coexist in one process. Robots are Kobuki-like differential drives moved by their
wheel motors through an acceleration ramp; harvesters are static cylinders; walls stand on the
area's border; obstacles are static boxes, cylinders and convex prisms on the floor.

Energy: at every physics step each harvester's DC power Y(P_in) is computed from the WET robot's
true position and yaw with the physics' models (Scenario.world_energy()), and integrated with the
trapezoid rule. Contacts and clearance are checked every `physics_hz // contact_hz` steps (at least
50 Hz simulated by default). benchmarks/testbed_physics.py measures the rates and solver settings.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType, TracebackType
from typing import Self

import numpy as np

from agents.drive import DriveLimits, wheel_speeds
from agents.interface import Command
from planner.floor import Obstacle
from planner.models import MIN_DISTANCE_M, EnergyModel, harvested_power_w
from testbed.config.bodies import WALL_HEIGHT_M, WALL_THICKNESS_M
from testbed.config.roster import is_wet
from testbed.config.scenario import Scenario
from testbed.sim.radio import Radio, ray_height_m


def _import_pybullet() -> ModuleType:
    """PyBullet, imported with file descriptors 1 and 2 on /dev/null and then restored."""
    import ctypes
    import importlib
    import os
    import sys

    # Its C code prints "pybullet build time: ..." on import, past sys.stdout: every command's output had it.
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        module = importlib.import_module("pybullet")
        ctypes.CDLL(None).fflush(None)  # a banner still in C's stdout buffer goes to /dev/null too
        return module
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


pb = _import_pybullet()

URDF_DIR = Path(__file__).resolve().parents[2] / "robots" / "urdf"

WET_ROBOT_ID = "wet0"
WHEEL_RADIUS_M = DriveLimits.wheel_radius_m
AXLE_M = DriveLimits.axle_m

# Kobuki: about 1 m/s^2 at the wheel rim (its velocity smoother's limit), 0.7 m/s top speed.
MAX_WHEEL_ACCEL_MPS2 = 1.0
MAX_WHEEL_SPEED_MPS = 0.7
# Motor torque limit per wheel: about what the tyre's grip passes to the floor (mu N r = 1 x 13 N x
# 0.035 m), so a robot pushing against something spins its wheels rather than climbing it.
WHEEL_TORQUE_NM = 0.5
# Bullet multiplies the two bodies' coefficients: tyre on floor 1.0, casters 0 (they roll freely).
WHEEL_FRICTION = 1.0
FLOOR_FRICTION = 1.0
BODY_FRICTION = 0.5

# Against PyBullet's defaults (50 iterations, residual 1e-7, cone friction) at 240 Hz, the reference:
# the solver stops once its residual is below 1e-4, and friction uses Bullet's pyramid (two
# directions) instead of the cone. Robots' motion stays within a few mm and 0.1 degree of the
# reference at 100 Hz or more, about twice as fast per step (benchmarks/testbed_physics.py).
DEFAULT_SOLVER_ITERATIONS = 50
DEFAULT_SOLVER_RESIDUAL = 1e-4
CONE_FRICTION = False
# The lowest rate measured within those bounds, and the fastest per simulated second: the rate
# itself is the scenario's [testbed] physics_hz (or the physics_hz argument).
RECOMMENDED_PHYSICS_HZ = 100
CONTACT_HZ = 30
# Energy is integrated (trapezoid rule) at this rate or a little above: at 0.2 m/s and 1.5 rad/s a
# robot moves 4 mm and turns 1.7 degrees between two samples.
ENERGY_HZ = 50
# A contact episode ends once the two bodies have been apart this long.
SEPARATION_S = 0.5
# A contact point counts as touching at this distance or less: Bullet keeps manifold points a
# little before bodies meet and a little after they part.
TOUCH_M = 1e-3
# Clearance is only computed for bodies whose bounding boxes come within the least clearance so far
# plus this margin.
CLEARANCE_MARGIN_M = 0.05

Pose = tuple[float, float, float]


def _yaw(quaternion: tuple[float, float, float, float]) -> float:
    """Heading of the body's +x axis projected on the floor."""
    x, y, z, w = quaternion
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def beam_half_width_rad(energy: EnergyModel) -> float:
    """Half the beam's width: the narrowest codebook sector's, since one fixed antenna forms every beam."""
    return energy.codebook.half_width_rad


class World:
    """The testbed's physics: robots, harvesters, walls; energy and contacts measured as it steps."""

    def __init__(
        self,
        scenario: Scenario,
        robots: Mapping[str, tuple[float, float, float]],
        physics_hz: int | None = None,
        solver_iterations: int | None = None,
        gui: bool = False,
        contact_hz: int = CONTACT_HZ,
        solver_residual: float | None = None,
        seed: int = 0,
    ) -> None:
        self.scenario = scenario
        self.physics_hz = int(physics_hz or scenario.testbed.physics_hz)
        self.dt = 1.0 / self.physics_hz
        self.solver_iterations = int(solver_iterations or DEFAULT_SOLVER_ITERATIONS)
        self.solver_residual = float(solver_residual or DEFAULT_SOLVER_RESIDUAL)
        self.limits = DriveLimits()
        self._steps = 0
        self.client_id = pb.connect(pb.GUI if gui else pb.DIRECT)
        if self.client_id < 0:
            raise RuntimeError("cannot connect to PyBullet" + (" (GUI: one per process)" if gui else ""))
        self._finalizer = weakref.finalize(self, _disconnect, self.client_id)
        try:
            self._build(robots, gui)
        except BaseException:
            self.close()
            raise

        self.energy_model = scenario.world_energy()
        harvesters = scenario.harvester_array()
        self._hx, self._hy = harvesters[:, 0].copy(), harvesters[:, 1].copy()
        self._cos_half = math.cos(beam_half_width_rad(self.energy_model))
        self._energy = np.zeros(len(harvesters))
        e = self.energy_model
        # P_in = c d^-n inside the beam: the channel folded into two constants for the per-step path.
        self._p_1m = e.power_w * 10.0 ** ((e.channel.rx_gain_dbi - e.channel.pathloss_1m_db) / 10.0)
        self._half_exponent = -e.channel.exponent / 2.0
        self.radio = self._make_radio(seed) if scenario.world.rf.model == "3gpp-inh" else None
        self._links_at = -1
        self._links: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.energy_every = max(1, self.physics_hz // ENERGY_HZ)
        self._p_dc = self.power()[1]

        self.contact_every = max(1, self.physics_hz // contact_hz)
        self._last_touch: dict[tuple[int, int], float] = {}
        self._wet_set = set(self.wet_bodies.values())
        self._collisions_wet = 0
        self._collisions_total = 0
        self.collision_log: list[tuple[float, str, str]] = []
        self._min_clearance = math.inf
        self._check_clearance()

    # --- building -----------------------------------------------------------------------------

    def _build(self, robots: Mapping[str, tuple[float, float, float]], gui: bool) -> None:
        cid = self.client_id
        pb.setPhysicsEngineParameter(
            fixedTimeStep=self.dt, numSolverIterations=self.solver_iterations, numSubSteps=0,
            solverResidualThreshold=self.solver_residual, enableConeFriction=int(CONE_FRICTION),
            deterministicOverlappingPairs=1, physicsClientId=cid,
        )
        pb.setGravity(0.0, 0.0, -9.81, physicsClientId=cid)
        w, h = self.scenario.area.size_m
        if gui:
            pb.configureDebugVisualizer(pb.COV_ENABLE_GUI, 0, physicsClientId=cid)
            pb.resetDebugVisualizerCamera(max(w, h) * 0.9, 0.0, -70.0, [w / 2.0, h / 2.0, 0.0],
                                          physicsClientId=cid)

        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid)
        self.floor = pb.createMultiBody(0, plane, physicsClientId=cid)
        pb.changeDynamics(self.floor, -1, lateralFriction=FLOOR_FRICTION, physicsClientId=cid)
        self.walls = self._make_walls()
        self.names: dict[int, str] = {self.floor: "floor", self.walls: "walls"}

        self.harvester_bodies: list[int] = []
        for k, (x, y) in enumerate(self.scenario.harvesters.positions):
            body = pb.loadURDF(str(URDF_DIR / "harvester.urdf"), [x, y, 0.0], useFixedBase=True,
                               physicsClientId=cid)
            self.harvester_bodies.append(body)
            self.names[body] = f"harvester{k}"
        self.obstacle_bodies: list[int] = []
        for k, obstacle in enumerate(self.scenario.obstacle_bodies()):
            body = self._make_obstacle(obstacle)
            self.obstacle_bodies.append(body)
            self.names[body] = f"obstacle{k}"
        # Static on static: no contact between obstacles and the floor, walls or harvesters is news.
        for body in self.obstacle_bodies:
            for other in [self.floor, self.walls, *self.harvester_bodies, *self.obstacle_bodies]:
                if other != body:
                    for link in range(-1, pb.getNumJoints(other, physicsClientId=cid)):
                        pb.setCollisionFilterPair(body, other, -1, link, 0, physicsClientId=cid)

        self.robot_ids: tuple[str, ...] = tuple(robots)
        self.bodies: dict[str, int] = {}
        self.wheels: dict[str, tuple[int, int]] = {}
        self._target: dict[str, tuple[float, float]] = {}
        self._wheel: dict[str, tuple[float, float]] = {}
        self._ramping: set[str] = set()
        for robot_id, (x, y, yaw) in robots.items():
            urdf = "wet_robot.urdf" if is_wet(robot_id) else "noncooperative.urdf"
            body = pb.loadURDF(
                str(URDF_DIR / urdf), [x, y, WHEEL_RADIUS_M], pb.getQuaternionFromEuler([0.0, 0.0, yaw]),
                flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid,
            )
            joints = {pb.getJointInfo(body, j, physicsClientId=cid)[1].decode(): j
                      for j in range(pb.getNumJoints(body, physicsClientId=cid))}
            left, right = joints["left_wheel_joint"], joints["right_wheel_joint"]
            pb.changeDynamics(body, -1, lateralFriction=BODY_FRICTION, linearDamping=0.0, angularDamping=0.0,
                              physicsClientId=cid)
            for wheel in (left, right):
                pb.changeDynamics(body, wheel, lateralFriction=WHEEL_FRICTION, spinningFriction=0.0,
                                  rollingFriction=0.0, physicsClientId=cid)
            for caster in ("front_caster_joint", "back_caster_joint"):
                pb.changeDynamics(body, joints[caster], lateralFriction=0.0, spinningFriction=0.0,
                                  rollingFriction=0.0, physicsClientId=cid)
            pb.setJointMotorControlArray(body, [left, right], pb.VELOCITY_CONTROL, targetVelocities=[0.0, 0.0],
                                         forces=[WHEEL_TORQUE_NM] * 2, physicsClientId=cid)
            self.bodies[robot_id] = body
            self.names[body] = robot_id
            self.wheels[robot_id] = (left, right)
            self._target[robot_id] = (0.0, 0.0)
            self._wheel[robot_id] = (0.0, 0.0)
        self.wet_body = self.bodies.get(WET_ROBOT_ID)
        # Every WET robot's body, id order: each one's transmitter radiates into its own beam.
        self.wet_bodies = {i: b for i, b in self.bodies.items() if is_wet(i)}

    def _make_walls(self) -> int:
        """One static body of four thin boxes, each its own link, inner faces on the area's border."""
        cid = self.client_id
        w, h = self.scenario.area.size_m
        t, z = WALL_THICKNESS_M, WALL_HEIGHT_M
        half_extents = [[w / 2 + t, t / 2, z / 2], [w / 2 + t, t / 2, z / 2],
                        [t / 2, h / 2 + t, z / 2], [t / 2, h / 2 + t, z / 2]]
        centres = [[w / 2, -t / 2, z / 2], [w / 2, h + t / 2, z / 2],
                   [-t / 2, h / 2, z / 2], [w + t / 2, h / 2, z / 2]]
        shapes = [pb.createCollisionShape(pb.GEOM_BOX, halfExtents=e, physicsClientId=cid) for e in half_extents]
        visuals = [pb.createVisualShape(pb.GEOM_BOX, halfExtents=e, rgbaColor=[0.6, 0.6, 0.6, 1],
                                        physicsClientId=cid) for e in half_extents]
        base = centres[0]
        # Separate links keep separate bounding boxes, so the clearance query's broadphase sees
        # only the walls that are near; one body keeps "the walls" one contact partner.
        walls = pb.createMultiBody(
            0, shapes[0], visuals[0], basePosition=base,
            linkMasses=[0.0] * 3, linkCollisionShapeIndices=shapes[1:], linkVisualShapeIndices=visuals[1:],
            linkPositions=[[x - base[0], y - base[1], zc - base[2]] for x, y, zc in centres[1:]],
            linkOrientations=[[0, 0, 0, 1]] * 3, linkInertialFramePositions=[[0, 0, 0]] * 3,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 3, linkParentIndices=[0] * 3,
            linkJointTypes=[pb.JOINT_FIXED] * 3, linkJointAxis=[[0, 0, 1]] * 3, physicsClientId=cid,
        )
        # Static on static: Bullet would still compute these contacts every step.
        for link in range(-1, 3):
            pb.setCollisionFilterPair(walls, self.floor, link, -1, 0, physicsClientId=cid)
        return walls

    def _make_obstacle(self, obstacle: Obstacle) -> int:
        """A static body standing on the floor: a box, an upright cylinder or a convex prism."""
        cid = self.client_id
        h = obstacle.height_m
        colour = [0.55, 0.45, 0.35, 1.0]
        core = obstacle.core_array()
        orientation = [0.0, 0.0, 0.0, 1.0]
        if obstacle.kind == "cylinder":
            centre = [*core[0], h / 2.0]
            shape = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=obstacle.radius_m, height=h, physicsClientId=cid)
            visual = pb.createVisualShape(pb.GEOM_CYLINDER, radius=obstacle.radius_m, length=h, rgbaColor=colour,
                                          physicsClientId=cid)
        elif obstacle.kind == "box":
            (x0, y0), (x1, y1), (x2, y2) = core[0], core[1], core[2]
            half = [math.hypot(x1 - x0, y1 - y0) / 2.0, math.hypot(x2 - x1, y2 - y1) / 2.0, h / 2.0]
            centre = [*core.mean(axis=0), h / 2.0]
            orientation = pb.getQuaternionFromEuler([0.0, 0.0, math.atan2(y1 - y0, x1 - x0)])
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            visual = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=colour, physicsClientId=cid)
        else:
            mid = core.mean(axis=0)
            centre = [*mid, h / 2.0]
            ring = core - mid
            vertices = [[x, y, z] for z in (-h / 2.0, h / 2.0) for x, y in ring]
            n = len(ring)
            # Bottom and top fans and the sides, each triangle counter-clockwise seen from outside.
            triangles = [[0, i + 1, i] for i in range(1, n - 1)] + [[n, n + i, n + i + 1] for i in range(1, n - 1)]
            for i in range(n):
                j = (i + 1) % n
                triangles += [[i, j, n + j], [i, n + j, n + i]]
            shape = pb.createCollisionShape(pb.GEOM_MESH, vertices=vertices, physicsClientId=cid)
            visual = pb.createVisualShape(pb.GEOM_MESH, vertices=vertices, indices=sum(triangles, []),
                                          rgbaColor=colour, physicsClientId=cid)
        return pb.createMultiBody(0, shape, visual, basePosition=centre, baseOrientation=orientation,
                                  physicsClientId=cid)

    # --- lifetime -----------------------------------------------------------------------------

    def close(self) -> None:
        """Disconnect the client; safe to call twice."""
        self._finalizer()

    @property
    def closed(self) -> bool:
        """Whether close() has released the client."""
        return not self._finalizer.alive

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # --- stepping -----------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        """Simulated seconds since the world was built."""
        return self._steps * self.dt

    @property
    def steps(self) -> int:
        """Physics steps taken."""
        return self._steps

    def set_command(self, robot_id: str, command: Command) -> None:
        """Target body velocity for a robot, held until changed; the wheels ramp toward it."""
        if robot_id not in self.bodies:
            raise KeyError(f"no robot {robot_id!r} (robots: {', '.join(self.robot_ids)})")
        left, right = wheel_speeds(command, self.limits)
        top = MAX_WHEEL_SPEED_MPS / WHEEL_RADIUS_M
        biggest = max(abs(left), abs(right))
        if biggest > top:
            left, right = left * top / biggest, right * top / biggest
        self._target[robot_id] = (left, right)
        if self._wheel[robot_id] != (left, right):
            self._ramping.add(robot_id)

    def step(self) -> None:
        """One physics step: wheel ramps, physics, energy, and contacts when due."""
        cid = self.client_id
        if self._ramping:
            self._ramp()
        pb.stepSimulation(physicsClientId=cid)
        self._steps += 1
        if self._steps % self.energy_every == 0:
            p_dc = self.power()[1]
            self._energy += (0.5 * self.dt * self.energy_every) * (self._p_dc + p_dc)
            self._p_dc = p_dc
        if self._steps % self.contact_every == 0:
            self._check_contacts()
            self._check_clearance()

    def _ramp(self) -> None:
        """Move every wheel one step's acceleration toward its target."""
        max_delta = MAX_WHEEL_ACCEL_MPS2 / WHEEL_RADIUS_M * self.dt
        for robot_id in list(self._ramping):
            current, target = self._wheel[robot_id], self._target[robot_id]
            dl, dr = target[0] - current[0], target[1] - current[1]
            biggest = max(abs(dl), abs(dr))
            # Both wheels ramp in proportion, so the path keeps the commanded curvature.
            if biggest <= max_delta:
                new = target
                self._ramping.discard(robot_id)
            else:
                new = (current[0] + dl * max_delta / biggest, current[1] + dr * max_delta / biggest)
            self._wheel[robot_id] = new
            pb.setJointMotorControlArray(self.bodies[robot_id], self.wheels[robot_id], pb.VELOCITY_CONTROL,
                                         targetVelocities=new, forces=[WHEEL_TORQUE_NM] * 2,
                                         physicsClientId=self.client_id)

    # --- state --------------------------------------------------------------------------------

    def pose(self, robot_id: str) -> Pose:
        """True pose (x, y, yaw) of a robot."""
        position, orientation = pb.getBasePositionAndOrientation(self.bodies[robot_id],
                                                                 physicsClientId=self.client_id)
        return position[0], position[1], _yaw(orientation)

    def velocity(self, robot_id: str) -> tuple[float, float]:
        """True world-frame velocity (vx, vy) of a robot."""
        linear, _ = pb.getBaseVelocity(self.bodies[robot_id], physicsClientId=self.client_id)
        return linear[0], linear[1]

    def yaw_rate(self, robot_id: str) -> float:
        """True yaw rate of a robot, rad/s."""
        return pb.getBaseVelocity(self.bodies[robot_id], physicsClientId=self.client_id)[1][2]

    @property
    def energy_j(self) -> np.ndarray:
        """Energy harvested so far by each harvester, scenario order."""
        return self._energy.copy()

    def power(self) -> tuple[np.ndarray, np.ndarray]:
        """RF power in and DC power out at each harvester, from the WET robot's current true pose."""
        p_in, p_dc, _ = self.links()
        return p_in, p_dc

    def links(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """RF power in, DC power out and line of sight at each harvester, from the WET robot's current
        true pose; computed once per physics step."""
        if self._links is None or self._links_at != self._steps:
            self._links = self._compute_links()
            self._links_at = self._steps
        return self._links

    def _compute_links(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k = len(self._hx)
        bodies = list(self.wet_bodies.values())
        if not bodies:
            return np.zeros(k), np.zeros(k), np.ones(k, dtype=bool)
        p_in, los = self._transmitter_links(bodies[0])
        strongest = p_in
        for body in bodies[1:]:
            # Incoherent transmitters: their RF powers add at the harvester, before its curve. A
            # harvester's line of sight is that of the link bringing it most power (wet0's if none).
            p, open_ = self._transmitter_links(body)
            los = np.where(p > strongest, open_, los)
            strongest = np.maximum(strongest, p)
            p_in = p_in + p
        return p_in, harvested_power_w(self.energy_model.curve, p_in), los

    def _transmitter_links(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """RF power one WET robot's transmitter puts at each harvester in its beam (0 outside), and
        each link's line of sight."""
        position, orientation = pb.getBasePositionAndOrientation(body, physicsClientId=self.client_id)
        yaw = _yaw(orientation)
        # The transmitter is taken at the robot's centre, as the planner's anchors are.
        dx = self._hx - position[0]
        dy = self._hy - position[1]
        d = np.sqrt(dx * dx + dy * dy)
        # In the beam when the angle between heading and bearing is at most half the beam's width:
        # heading . (dx, dy) >= d cos(half), edges included.
        inside = dx * math.cos(yaw) + dy * math.sin(yaw) >= d * self._cos_half - 1e-12
        if self.radio is None:
            p = np.where(inside, self._p_1m * np.maximum(dx * dx + dy * dy, MIN_DISTANCE_M ** 2)
                         ** self._half_exponent, 0.0)
            return p, np.ones(len(d), dtype=bool)
        links = self.radio.links(position[0], position[1], self.time_s, body, wanted=inside)
        return np.where(inside, links.p_w, 0.0), links.los

    def _make_radio(self, seed: int) -> Radio:
        """The 3gpp-inh radio over this world's bodies: obstacles and robots as [world.rf] blockers says."""
        s = self.scenario
        rf = s.world.rf
        f = s.transmitter.frequency_hz
        obstacles = [(body, item.body(), item.penetration_loss_db(f))
                     for body, item in zip(self.obstacle_bodies, s.obstacles, strict=True)] if "obstacles" in rf.blockers else []
        robots = dict.fromkeys(self.bodies.values(), rf.robot_loss_db) if "robots" in rf.blockers else {}
        return Radio(pb, self.client_id, rf, frequency_hz=f, power_w=s.transmitter.power_w,
                     rx_gain_dbi=s.channel.rx_gain_dbi, harvesters=s.harvester_array(), area_m=s.area.size_m,
                     robots=robots, obstacles=obstacles, seed=seed,
                     ray_z_m=ray_height_m([o.height_m for o in s.obstacles]),
                     transmitters=list(self.wet_bodies.values()))

    @property
    def collisions(self) -> dict[str, int]:
        """Contact episodes so far: those involving the WET robot, and between any two bodies."""
        return {"wet_robot": self._collisions_wet, "total": self._collisions_total}

    @property
    def min_clearance_m(self) -> float:
        """Least surface distance seen from the WET robot to any other body; negative: penetration."""
        return self._min_clearance

    def clearance_m(self) -> float:
        """Current surface distance from the WET robot to the nearest other body."""
        return self._clearance(math.inf)

    def proximity(self, robot_id: str, range_m: float) -> list[tuple[float, float]]:
        """The nearest point of each body within range_m of a robot's base, in the robot's frame."""
        cid = self.client_id
        body = self.bodies[robot_id]
        lo, hi = pb.getAABB(body, -1, physicsClientId=cid)
        near = pb.getOverlappingObjects([v - range_m for v in lo], [v + range_m for v in hi],
                                        physicsClientId=cid) or ()
        # Each wall is a link of its own; a robot's or harvester's base encloses the rest of it.
        parts = sorted({(b, link if b == self.walls else -1) for b, link in near if b not in (body, self.floor)})
        x, y, yaw = self.pose(robot_id)
        c, s = math.cos(yaw), math.sin(yaw)
        points = []
        for other, link in parts:
            hits = pb.getClosestPoints(body, other, range_m, linkIndexA=-1, linkIndexB=link, physicsClientId=cid)
            if hits:
                px, py, _ = min(hits, key=lambda h: h[8])[6]
                dx, dy = px - x, py - y
                points.append((c * dx + s * dy, -s * dx + c * dy))
        return points

    # --- contacts -----------------------------------------------------------------------------

    def _check_contacts(self) -> None:
        now = self.time_s
        floor = self.floor
        touching = {
            (p[1], p[2]) for p in pb.getContactPoints(physicsClientId=self.client_id)
            if p[1] != floor and p[2] != floor and p[8] <= TOUCH_M
        }
        for a, b in touching:
            pair = (a, b) if a < b else (b, a)
            last = self._last_touch.get(pair)
            if last is None or now - last > SEPARATION_S:
                self._collisions_total += 1
                if pair[0] in self._wet_set or pair[1] in self._wet_set:
                    self._collisions_wet += 1
                self.collision_log.append((now, self.names[pair[0]], self.names[pair[1]]))
            self._last_touch[pair] = now

    def _check_clearance(self) -> None:
        self._min_clearance = min(self._min_clearance, self._clearance(self._min_clearance))

    def _clearance(self, below: float) -> float:
        """Least surface distance from a WET robot to bodies that could come closer than `below`."""
        return min((self._body_clearance(body, below) for body in self.wet_bodies.values()), default=math.inf)

    def _body_clearance(self, wet: int, below: float) -> float:
        """Least surface distance from one WET robot's body to bodies that could come closer than `below`."""
        cid = self.client_id
        cutoff = min(below + CLEARANCE_MARGIN_M, 2.0 * max(self.scenario.area.size_m))
        # Only bodies whose bounding boxes reach into the WET robot's, grown by the cutoff, can be
        # that close: the broadphase answers that in one call.
        lo, hi = pb.getAABB(wet, -1, physicsClientId=cid)
        near = pb.getOverlappingObjects([v - cutoff for v in lo], [v + cutoff for v in hi],
                                        physicsClientId=cid) or ()
        best = math.inf
        for body in {b for b, _ in near if b != wet and b != self.floor}:
            # The base's cylinder encloses the wheels and casters, so base to body is the clearance.
            points = pb.getClosestPoints(wet, body, cutoff, linkIndexA=-1, physicsClientId=cid)
            if points:
                best = min(best, *(p[8] for p in points))
        return best


def _disconnect(client_id: int) -> None:
    """Release a PyBullet client if it is still connected."""
    if pb.isConnected(physicsClientId=client_id):
        pb.disconnect(physicsClientId=client_id)
