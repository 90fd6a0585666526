"""Random tabletop scenes from the catalog, settled by physics, in a `World`.

Shared by the dataset generator and the arm node, so it holds no dataset logic: it only
chooses objects, drops them into the workspace of the requested mode and lets them settle.
Everything random comes from `SceneRequest.seed`, and physics runs a fixed number of steps
per check, so the same request gives the same scene.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from crog_ros.sim.catalog import Catalog, Instance, MeshBody, Shape
from crog_ros.sim.world import World

MODES = ("isolated", "cluttered")
MAX_OBJECTS = 20
GAP_ISOLATED = 0.015  # m between footprints of neighbours in isolated mode
EDGE_MARGIN = 0.05  # m a footprint may hang over the workspace border
FILL_LIMIT = {"isolated": 0.5, "cluttered": 1.6}  # footprint area / workspace area
SETTLE_CHUNK = 24  # steps between rest checks
SETTLE_MAX_STEPS = 720  # 3 s of simulated time
REST_LIN, REST_ANG = 0.005, 0.05  # m/s, rad/s under which a body counts as at rest
PLACE_TRIES = 200  # isolated mode: rejection sampling
ROOMY_TRIES_FACTOR = 3  # more tries beside objects with a target_room around them
ROOM_REDROPS = 4  # drops after the first when something settled inside a target_room
ROOM_KEPT = 0.5  # fraction of target_room that must stay free after settling
CLUTTER_CANDIDATES = 20  # cluttered mode: keep the lowest of these spots
MAX_PILE = 0.25  # m: highest top of a pile, to stay in view and settle quickly
MAX_TARGET_ROOM = 0.1  # m: more would leave no cluttered region to speak of


@dataclass
class SceneRequest:
    """What scene to build. `num_objects` counts everything, forced entries included.

    categories: one object of each listed category (the targets a caller wants present).
    instances: these exact instance labels.
    distractors: extra objects that share the category of an object chosen before them
    (a different instance when the category has one), so that referring needs attributes or
    relations. stack_prob: chance (cluttered mode) that an object is dropped on a flat-topped one.
    target_room: metres of table kept clear around every object of the forced categories (those
    of `categories`, `instances` and the distractors: the objects a caller will ask for), and
    nothing is dropped on them, so that fingers and palm have room to reach down beside them.
    They are placed first, on the table; the others pack and pile around them as usual. 0 (the
    dataset's setting) places them like any other object, from the same random stream.
    """

    seed: int = 0
    num_objects: int = 8
    mode: str = "cluttered"
    categories: list[str] = field(default_factory=list)
    instances: list[str] = field(default_factory=list)
    distractors: int = 0
    stack_prob: float = 0.25
    target_room: float = 0.0


@dataclass
class SceneObject:
    uid: int  # instance id written in the mask PNG (1..N)
    body_id: int
    label: str  # OCID label, e.g. "apple_2"
    category: str
    instance: str  # canonical instance name, e.g. "granny smith apple"
    color: str
    attribute: str
    pose: tuple[float, ...]  # x, y, z, qx, qy, qz, qw (world)
    size: tuple[float, float, float]  # body extents in the object frame
    shape: str  # box | cylinder | sphere | capsule | mesh
    aabb: tuple[tuple[float, float, float], tuple[float, float, float]]  # world min, max (tight)
    hull: np.ndarray | None = None  # mesh bodies: (K, 3) object-frame convex hull vertices

    @property
    def position(self) -> np.ndarray:
        return np.asarray(self.pose[:3])

    @property
    def rotation(self) -> np.ndarray:
        """3x3 world-from-object rotation."""
        return np.asarray(p.getMatrixFromQuaternion(self.pose[3:])).reshape(3, 3)


@dataclass
class Scene:
    request: SceneRequest | None  # None for SceneBuilder.build_fixed
    objects: list[SceneObject]
    removed: list[str]  # labels of objects that fell off the table while settling

    def by_uid(self, uid: int) -> SceneObject:
        return next(o for o in self.objects if o.uid == uid)

    def by_body(self, body_id: int) -> SceneObject:
        return next(o for o in self.objects if o.body_id == body_id)


class SceneBuilder:
    """Builds scenes in one World; `build` first clears the previous scene."""

    def __init__(self, world: World, catalog: Catalog | None = None):
        self.world = world
        self.catalog = catalog or Catalog.load()
        self._shapes: dict[str, tuple[int, int]] = {}  # label -> (collision, visual) shape ids
        self._textures: dict[str, int] = {}  # PNG path -> pybullet texture id
        self._bodies: list[int] = []
        cfg = world.config
        self.table_half = (cfg["table"]["size"][0] / 2, cfg["table"]["size"][1] / 2)
        self.regions = {m: (tuple(cfg["workspace"][m]["x"]), tuple(cfg["workspace"][m]["y"]))
                        for m in MODES}

    # ------------------------------------------------------------------ public
    def build(self, request: SceneRequest) -> Scene:
        self._check(request)
        self.clear()
        rng = np.random.default_rng(request.seed)
        chosen, wanted = self._choose(request, rng)
        self._check_capacity(chosen, request.mode)
        # a neighbour may topple or roll into a room while the scene settles: drop again (the
        # same objects, the random stream going on) until the rooms hold
        for drop in range(1 + ROOM_REDROPS):
            if drop:
                self.clear()
            scene = self._drop(request, self._place(chosen, wanted, request, rng))
            crowded = _crowded(scene, wanted, request.target_room)
            if not crowded:
                return scene
        raise ValueError(f"scene request: no settled scene kept {request.target_room} m free "
                         f"around the {'/'.join(sorted(wanted))} objects in {drop + 1} drops "
                         f"(last: {crowded})")

    def build_fixed(self, placements: list[tuple[str, float, float, float]]) -> Scene:
        """A scene of given objects [(label, x, y, yaw)], each dropped onto the table in its
        rest pose (for tests, demos and hand-made setups; no overlap check)."""
        self.clear()
        placed = []
        for label, x, y, yaw in placements:
            inst = self.catalog.instance(label)
            placed.append((inst, (float(x), float(y), inst.rest_extents[2] / 2 + 0.002), yaw))
        return self._drop(None, placed)

    def _drop(self, request: SceneRequest | None, placed: list) -> Scene:
        for inst, pos, yaw in placed:
            self._bodies.append(self._spawn(inst, pos, yaw))
        self._settle()
        return self._collect(request, [inst for inst, _, _ in placed])

    def clear(self) -> None:
        """Remove the objects of the last scene (the world's fixed bodies stay)."""
        for body in self._bodies:
            p.removeBody(body, physicsClientId=self.world.client)
        self._bodies = []

    # ------------------------------------------------------------------ choosing
    def _check(self, req: SceneRequest) -> None:
        if req.mode not in MODES:
            raise ValueError(f"scene request: mode must be one of {MODES}, got {req.mode!r}")
        if not 1 <= req.num_objects <= MAX_OBJECTS:
            raise ValueError(f"scene request: num_objects must be in 1..{MAX_OBJECTS}, "
                             f"got {req.num_objects}")
        for c in req.categories:
            self.catalog.category(c)
        for label in req.instances:
            self.catalog.instance(label)
        forced = len(req.categories) + len(req.instances) + req.distractors
        check_target_room(req.target_room)
        if req.distractors < 0 or forced > req.num_objects:
            raise ValueError(f"scene request: {len(req.categories)} categories + "
                             f"{len(req.instances)} instances + {req.distractors} distractors "
                             f"do not fit in num_objects={req.num_objects}")

    def _choose(self, req: SceneRequest, rng) -> tuple[list[Instance], set[str]]:
        """The scene's instances in drop order, and the forced ones' categories."""
        cat = self.catalog
        chosen = [cat.instance(label) for label in req.instances]
        for c in req.categories:
            chosen.append(cat.instance(rng.choice(cat.category(c).instances)))
        for _ in range(req.distractors):
            if chosen:
                base = chosen[rng.integers(len(chosen))].category
            else:
                base = rng.choice(sorted(cat.categories))
            used = {i.label for i in chosen}
            labels = list(cat.category(base).instances)
            fresh = [lab for lab in labels if lab not in used]
            chosen.append(cat.instance(rng.choice(fresh or labels)))
        wanted = {i.category for i in chosen}
        labels = sorted(cat.instances)
        while len(chosen) < req.num_objects:
            chosen.append(cat.instance(rng.choice(labels)))
        order = rng.permutation(len(chosen))
        return [chosen[i] for i in order], wanted

    def _check_capacity(self, chosen: list[Instance], mode: str) -> None:
        (x0, x1), (y0, y1) = self.regions[mode]
        area = (x1 - x0 + 2 * EDGE_MARGIN) * (y1 - y0 + 2 * EDGE_MARGIN)
        need = sum(i.rest_extents[0] * i.rest_extents[1] for i in chosen)
        if need > FILL_LIMIT[mode] * area:
            raise ValueError(
                f"scene request: {len(chosen)} objects need {need:.3f} m^2 of table but the "
                f"{mode} workspace holds at most {FILL_LIMIT[mode] * area:.3f} m^2")

    # ------------------------------------------------------------------ placing
    def _place(self, chosen: list[Instance], wanted: set[str], req: SceneRequest, rng) -> list:
        """[(instance, (x, y, z), yaw)]: drop poses, each above or clear of the ones before.

        Isolated: footprints (yaw-rotated boxes) keep GAP_ISOLATED apart. Cluttered: with
        `stack_prob` right on top of a flat-topped object, else the lowest of
        CLUTTER_CANDIDATES random spots (objects pack before they pile up); a pile never
        exceeds MAX_PILE, and when the cluttered region is full the object spills over into
        the isolated region around it. With `target_room`, the forced categories' objects go
        first, standing clear of each other by it, and every later footprint keeps it from them.
        """
        roomy = [i.category in wanted and req.target_room > 0 for i in chosen]
        if any(roomy):  # stable: the roomy ones first, each group in its drawn order
            order = sorted(range(len(chosen)), key=lambda k: not roomy[k])
            chosen, roomy = [chosen[k] for k in order], [roomy[k] for k in order]
        placed, boxes = [], []  # boxes: (xmin, xmax, ymin, ymax, top, flat_top, room)
        for inst, is_roomy in zip(chosen, roomy, strict=True):
            mine_room = req.target_room if is_roomy else 0.0
            flat = [b for b in boxes if b[5]]
            if req.mode == "isolated":
                plans = [("isolated", None)]
            else:
                plans = [("cluttered", None), ("isolated", None)]
                if not mine_room and flat and rng.random() < req.stack_prob:
                    plans.insert(0, ("cluttered", flat))
            keep_clear = req.mode == "isolated" or mine_room > 0
            for region, supports in plans:
                best = self._spot(inst, region, supports, boxes, keep_clear, mine_room, rng)
                if best is not None:
                    break
            else:
                raise ValueError(f"scene request: no free place for {inst.label} in the "
                                 f"{req.mode} workspace")
            base, mine, x, y, yaw = best
            ez = inst.rest_extents[2]
            z = base + ez / 2 + 0.002
            flat_top = inst.body.shape == "box" or (inst.body.shape == "cylinder"
                                                   and inst.pose == "upright")
            # deliberate stacks go on low flat-topped objects that stand on the table and
            # have no room asked around them
            boxes.append((*mine, z + ez / 2,
                          flat_top and ez < 0.12 and base == 0.0 and not mine_room, mine_room))
            placed.append((inst, (x, y, z), yaw))
        return placed

    def _spot(self, inst: Instance, region: str, supports, boxes, keep_clear: bool,
              room: float, rng):
        """(base_z, footprint, x, y, yaw) of the lowest acceptable random spot, or None.
        A spot keeps each placed footprint's room (and `room` of its own) clear."""
        (x0, x1), (y0, y1) = self.regions[region]
        ex, ey, ez = inst.rest_extents
        best, seen = None, 0
        # spots inside a room do not count towards the CLUTTER_CANDIDATES compared, and rooms
        # leave fewer free spots to find
        roomy = any(b[6] for b in boxes)
        if keep_clear or roomy:
            tries = PLACE_TRIES * (ROOMY_TRIES_FACTOR if roomy else 1)
        else:
            tries = CLUTTER_CANDIDATES
        for _ in range(tries):
            yaw = float(rng.uniform(-math.pi, math.pi))
            c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
            hx, hy = (c * ex + s * ey) / 2, (s * ex + c * ey) / 2
            if supports:
                b = supports[rng.integers(len(supports))]
                x = (b[0] + b[1]) / 2 + rng.uniform(-0.01, 0.01)
                y = (b[2] + b[3]) / 2 + rng.uniform(-0.01, 0.01)
            else:
                x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
            mine = (x - hx, x + hx, y - hy, y + hy)
            if keep_clear:
                if any(_overlap(mine, b, max(GAP_ISOLATED, b[6], room)) for b in boxes):
                    continue
                return 0.0, mine, x, y, yaw
            if roomy and any(b[6] and _overlap(mine, b, b[6]) for b in boxes):
                continue
            base = max((b[4] for b in boxes if _overlap(mine, b, 0.0)), default=0.0)
            if base + ez <= MAX_PILE and (best is None or base < best[0]):
                best = (base, mine, x, y, yaw)
                if supports:
                    break
            seen += 1
            if seen == CLUTTER_CANDIDATES:
                break
        return best

    def _spawn(self, inst: Instance, pos, yaw: float) -> int:
        cid = self.world.client
        col, vis = self._shape_ids(inst)
        roll = math.pi / 2 if inst.pose == "lying" else 0.0
        orn = p.getQuaternionFromEuler((roll, 0.0, yaw))
        body = p.createMultiBody(inst.mass, col, vis, basePosition=pos, baseOrientation=orn,
                                 physicsClientId=cid)
        p.changeDynamics(body, -1, lateralFriction=inst.friction,
                         rollingFriction=inst.rolling_friction,
                         spinningFriction=inst.spinning_friction, angularDamping=0.2,
                         physicsClientId=cid)
        texture = getattr(inst.body, "texture", "")
        if texture:
            if texture not in self._textures:
                self._textures[texture] = p.loadTexture(texture, physicsClientId=cid)
            p.changeVisualShape(body, -1, textureUniqueId=self._textures[texture],
                                physicsClientId=cid)
        return body

    def _shape_ids(self, inst: Instance) -> tuple[int, int]:
        """Collision and visual shapes per instance, created once per World and shared."""
        if inst.label not in self._shapes:
            cid = self.world.client
            body = inst.body
            if isinstance(body, MeshBody):
                c = body.collision
                col = p.createCollisionShape(p.GEOM_MESH, fileName=c.file, meshScale=c.scale,
                                             collisionFramePosition=c.pos,
                                             collisionFrameOrientation=c.quat,
                                             physicsClientId=cid)
            elif inst.colliding_decor:
                solid = [body, *inst.colliding_decor]
                geoms = [_geom(s, collision=True) for s in solid]
                col = p.createCollisionShapeArray(
                    **_primitive_arrays(geoms, length_key="height"),
                    collisionFramePositions=[list(s.pos) for s in solid],
                    collisionFrameOrientations=[p.getQuaternionFromEuler(s.euler)
                                                for s in solid],
                    physicsClientId=cid)
            else:
                col = p.createCollisionShape(**_geom(body, collision=True), physicsClientId=cid)
            parts = [body, *inst.decor]
            geoms = [_geom(s, collision=False) for s in parts]
            vis = p.createVisualShapeArray(
                **_primitive_arrays(geoms, length_key="length"),
                fileNames=[g.get("fileName", "") for g in geoms],
                meshScales=[g.get("meshScale", [1.0, 1.0, 1.0]) for g in geoms],
                visualFramePositions=[list(g.get("pos", s.pos)) for g, s in zip(geoms, parts,
                                                                                 strict=True)],
                visualFrameOrientations=[g.get("quat", p.getQuaternionFromEuler(s.euler))
                                         for g, s in zip(geoms, parts, strict=True)],
                rgbaColors=[list(s.rgba) for s in parts],
                physicsClientId=cid)
            self._shapes[inst.label] = (col, vis)
        return self._shapes[inst.label]

    # ------------------------------------------------------------------ settling
    def _settle(self) -> None:
        cid = self.world.client
        for _ in range(0, SETTLE_MAX_STEPS, SETTLE_CHUNK):
            self.world.step(SETTLE_CHUNK)
            moving = False
            for body in self._bodies:
                lin, ang = p.getBaseVelocity(body, physicsClientId=cid)
                if np.linalg.norm(lin) > REST_LIN or np.linalg.norm(ang) > REST_ANG:
                    moving = True
                    break
            if not moving:
                return

    def _collect(self, req: SceneRequest | None, instances: list[Instance]) -> Scene:
        cid = self.world.client
        objects, removed, kept = [], [], []
        hx, hy = self.table_half
        for inst, body in zip(instances, self._bodies, strict=True):
            pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
            if pos[2] < -0.01 or abs(pos[0]) > hx or abs(pos[1]) > hy:
                p.removeBody(body, physicsClientId=cid)
                removed.append(inst.label)
                continue
            hull = getattr(inst.body, "hull", None)
            if hull is not None:
                placed = hull @ np.reshape(p.getMatrixFromQuaternion(orn), (3, 3)).T + pos
                lo, hi = placed.min(axis=0), placed.max(axis=0)
            else:
                lo, hi = tight_aabb(inst.body.shape, inst.body.size, pos, orn)
            kept.append(body)
            objects.append(SceneObject(
                uid=len(objects) + 1, body_id=body, label=inst.label, category=inst.category,
                instance=inst.names[0], color=inst.color, attribute=inst.attribute,
                pose=(*pos, *orn), size=inst.body.size, shape=inst.body.shape,
                aabb=(tuple(map(float, lo)), tuple(map(float, hi))), hull=hull))
        self._bodies = kept
        return Scene(req, objects, removed)


def tight_aabb(shape: str, size, pos, orn) -> tuple[tuple, tuple]:
    """World AABB (min, max) of a primitive body at pos/orn (xyzw); pybullet's getAABB is
    loose for rotated capsules and cylinders."""
    R = np.abs(np.reshape(p.getMatrixFromQuaternion(orn), (3, 3)))
    d, _, h = size
    if shape == "box":
        half = R @ (np.asarray(size) / 2)
    elif shape == "sphere":
        half = np.full(3, d / 2)
    else:  # axis = object z = column 2 of R
        a = R[:, 2]
        straight = (h - d) / 2 if shape == "capsule" else h / 2
        rim = d / 2 if shape == "capsule" else d / 2 * np.sqrt(np.clip(1 - a**2, 0, 1))
        half = a * straight + rim
    c = np.asarray(pos)
    return tuple(map(float, c - half)), tuple(map(float, c + half))


def _crowded(scene: Scene, wanted: set[str], room: float) -> str:
    """'' when every object of the `wanted` categories stands on the table with ROOM_KEPT of
    `room` free around its footprint; else what intrudes on which."""
    if room <= 0:
        return ""
    for t in scene.objects:
        if t.category not in wanted:
            continue
        (tx0, ty0, tz0), (tx1, ty1, _) = t.aabb
        if tz0 > 0.01:
            return f"{t.label} does not stand on the table"
        for o in scene.objects:
            (x0, y0, _), (x1, y1, _) = o.aabb
            if o is not t and _overlap((tx0, tx1, ty0, ty1), (x0, x1, y0, y1), ROOM_KEPT * room):
                return f"{o.label} beside {t.label}"
    return ""


def check_target_room(room: float) -> float:
    """`room` when it is a valid SceneRequest.target_room, else ValueError."""
    if not 0.0 <= room <= MAX_TARGET_ROOM:
        raise ValueError(f"scene request: target_room must be in 0..{MAX_TARGET_ROOM} m, "
                         f"got {room}")
    return room


def _overlap(a, b, gap: float) -> bool:
    return a[0] < b[1] + gap and b[0] < a[1] + gap and a[2] < b[3] + gap and b[2] < a[3] + gap


def _primitive_arrays(geoms: list[dict], length_key: str) -> dict:
    """The per-part lists that pybullet's create*ShapeArray calls share, from _geom dicts;
    a cylinder's length is "height" in a collision shape and "length" in a visual one."""
    return {"shapeTypes": [g["shapeType"] for g in geoms],
            "radii": [g.get("radius", 0.0) for g in geoms],
            "halfExtents": [g.get("halfExtents", [0.0, 0.0, 0.0]) for g in geoms],
            "lengths": [g.get(length_key, 0.0) for g in geoms]}


def _geom(s: Shape | MeshBody, collision: bool) -> dict:
    """pybullet createCollisionShape / createVisualShapeArray arguments of one primitive (or,
    for the visual array, of a mesh body's visual mesh)."""
    if isinstance(s, MeshBody):
        v = s.visual
        return {"shapeType": p.GEOM_MESH, "fileName": v.file, "meshScale": list(v.scale),
                "pos": v.pos, "quat": v.quat}
    d, _, h = s.size
    if s.shape == "box":
        return {"shapeType": p.GEOM_BOX, "halfExtents": [v / 2 for v in s.size]}
    if s.shape == "sphere":
        return {"shapeType": p.GEOM_SPHERE, "radius": d / 2}
    length = h - d if s.shape == "capsule" else h  # pybullet capsule length excludes the caps
    key = "height" if collision else "length"
    kind = p.GEOM_CAPSULE if s.shape == "capsule" else p.GEOM_CYLINDER
    return {"shapeType": kind, "radius": d / 2, key: length}
