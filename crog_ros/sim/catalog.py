"""The object catalog (sim/catalog.yaml, plus an optional user catalog) as validated records.

Validation happens once at load time so that a typo in the YAML (an unknown colour, a shape
that no gripper could hold, a missing mesh file) fails with the file and the entry's name
instead of a broken scene later.

A user catalog (`Catalog.load(user=...)`, `crog data generate --catalog`, the arm node's
`catalog` parameter) has the layout of the built-in one and is merged on top of it: new colours
and categories are added; a category that exists already needs `replace: true` (the user's
category replaces it) or `extend: true` (the user's instances are added to it). Paths in a file
are relative to that file. A body is a pybullet primitive or a mesh (see docs/your_objects.md).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as p
import yaml

from crog_ros import sim_dir
from crog_ros.sim import mesh as meshes

SHAPES = ("box", "cylinder", "sphere", "capsule")
POSES = ("upright", "lying")
MAX_GRASP_EXTENT = 0.075  # m: 85 mm stroke minus finger clearance
MAX_HEIGHT = 0.20  # m
DECOR_COLLIDES_OUT = 0.003  # m out of the body: a decor part that collides (Instance)
DECOR_COLLIDES_MIN = 0.010  # m: ... when it is at least this thick


@dataclass(frozen=True)
class Shape:
    """One primitive in the object frame: `size` = full extents (see catalog.yaml header)."""

    shape: str
    size: tuple[float, float, float]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    euler: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (0.5, 0.5, 0.5, 1.0)


@dataclass(frozen=True, eq=False)
class MeshBody:
    """A mesh body in the object frame (z up, origin at the centre of the collision geometry's
    bounding box, like the primitives'); `size` = full extents of that box."""

    visual: meshes.Geometry
    collision: meshes.Geometry  # pybullet makes one convex hull of each OBJ object (`o`)
    size: tuple[float, float, float]
    hull: np.ndarray  # (K, 3) vertices of the convex hull of the collision geometry
    texture: str = ""  # PNG applied to the visual mesh ("" = the mesh's own material)
    rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    shape: str = "mesh"
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    euler: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Color:
    name: str
    rgba: tuple[float, float, float, float]
    names: tuple[str, ...]


@dataclass(frozen=True)
class Instance:
    label: str  # OCID label, e.g. "apple_2"
    category: str
    names: tuple[str, ...]  # instance names and paraphrases ("granny smith apple", ...)
    attribute: str  # instance-level attribute value ("granny smith")
    attribute_type: str  # brand / flavour / variety / ...
    color: str  # main colour name (key of Catalog.colors)
    body: Shape | MeshBody  # the collision shape (a mesh body is its own visual too)
    decor: tuple[Shape, ...]  # visual-only shapes
    mass: float
    pose: str  # upright | lying
    friction: float
    rolling_friction: float
    spinning_friction: float

    @property
    def rest_extents(self) -> tuple[float, float, float]:
        """Axis-aligned (x, y, z) extents of the body in its rest pose (yaw 0)."""
        x, y, z = self.body.size
        return (x, z, y) if self.pose == "lying" else (x, y, z)

    @property
    def colliding_decor(self) -> tuple[Shape, ...]:
        """Decor parts that collide as well: those standing out of a primitive body by more
        than ``DECOR_COLLIDES_OUT`` and at least ``DECOR_COLLIDES_MIN`` thick (a pear's neck,
        a bottle's cap, a tissue). The depth camera sees them, so the grasp check plans on
        them; visual-only they were phantoms the fingers closed through. Stems, labels and
        prints stay visual."""
        if isinstance(self.body, MeshBody):
            return ()
        lo, hi = _bounds(self.body)
        return tuple(d for d in self.decor
                     if min(d.size) >= DECOR_COLLIDES_MIN
                     and max(np.max(_bounds(d)[1] - hi), np.max(lo - _bounds(d)[0]))
                     > DECOR_COLLIDES_OUT)

    @property
    def footprint_radius(self) -> float:
        """Radius of the circle that holds the rest-pose footprint (for placement)."""
        x, y, _ = self.rest_extents
        return 0.5 * math.hypot(x, y)


def _bounds(shape: Shape) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds of a primitive in its instance's frame (a rotated part: its
    bounding sphere)."""
    size = np.asarray(shape.size, float)
    half = np.full(3, size[0] / 2) if shape.shape == "sphere" else size / 2
    if any(shape.euler):
        half = np.full(3, float(np.linalg.norm(half)))
    pos = np.asarray(shape.pos, float)
    return pos - half, pos + half


@dataclass(frozen=True)
class Category:
    name: str
    names: tuple[str, ...]  # names of this category alone
    instances: tuple[str, ...]  # labels
    # per-category keys the catalog code does not interpret itself (e.g. everyday names read
    # by other modules), passed through from whichever file defined the category
    extra: dict = field(default_factory=dict, compare=False)
    everyday_names: tuple[str, ...] = ()  # looser names other categories may share ("box")


@dataclass(frozen=True)
class Catalog:
    colors: dict[str, Color]
    categories: dict[str, Category]
    instances: dict[str, Instance]
    path: str = ""  # the built-in catalog file
    user_path: str = ""  # the user catalog merged on top ("" = none)

    @classmethod
    def load(cls, path: str | Path | None = None, user: str | Path | None = None) -> Catalog:
        """The catalog at `path` (default: the shipped sim/catalog.yaml) with the user catalog
        `user` merged on top of it."""
        path = Path(path) if path else sim_dir() / "catalog.yaml"
        raw = _read(path)
        if user:
            raw = _merge(raw, _read(Path(user)), str(user))
        try:
            cat = _parse(raw, str(path))
        except (KeyError, TypeError, AttributeError) as err:
            where = f"{path}" + (f" + {user}" if user else "")
            raise ValueError(f"{where}: malformed catalog ({type(err).__name__}: {err})") from err
        return Catalog(cat.colors, cat.categories, cat.instances, str(path),
                       str(user) if user else "")

    @classmethod
    def of_dataset(cls, root: str | Path) -> Catalog:
        """The catalog a generated set was written from (its dataset card names the user
        catalog); the built-in one for sets without a card."""
        card = Path(root) / "dataset_card.json"
        user = ""
        if card.is_file():
            import json

            user = json.loads(card.read_text()).get("catalog", {}).get("user", "")
        return cls.load(user=user or None)

    def instance(self, label: str) -> Instance:
        try:
            return self.instances[label]
        except KeyError:
            raise ValueError(f"unknown catalog instance {label!r} (see {self.sources})") from None

    def category(self, name: str) -> Category:
        try:
            return self.categories[name]
        except KeyError:
            raise ValueError(f"unknown catalog category {name!r} (see {self.sources})") from None

    @property
    def sources(self) -> str:
        return self.path + (f" + {self.user_path}" if self.user_path else "")


class _UniqueKeyLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """YAML loader that rejects a key given twice in one mapping (plain YAML keeps the last,
    which would silently drop an instance with a duplicated label); libyaml's parser where
    PyYAML has it (the pure-Python one takes seconds for the catalog)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


CATEGORY_KEYS = ("names", "everyday_names", "instances", "replace", "extend")  # others: extra
BODY_PATH_KEYS = ("mesh", "collision", "texture")


def _read(path: Path) -> dict:
    """One catalog file, each category and instance stamped with its file (for errors), body
    paths made absolute against the file's folder and the file's `defaults` filled in."""
    try:
        raw = yaml.load(path.read_text(), Loader=_UniqueKeyLoader)
    except FileNotFoundError:
        raise FileNotFoundError(f"object catalog not found: {path}") from None
    except yaml.YAMLError as err:
        raise ValueError(f"{path}: not valid YAML: {err}") from err
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: a catalog is a mapping with `colors` and/or `categories`")
    defaults = raw.get("defaults") or {}
    for cat, c in (raw.get("categories") or {}).items():
        if not isinstance(c, dict) or not isinstance(c.get("instances", {}), dict):
            raise ValueError(f"{path}: categories.{cat}: expected a mapping with `instances`")
        c["_source"] = str(path)
        for label, e in (c.get("instances") or {}).items():
            if not isinstance(e, dict):
                raise ValueError(f"{path}: categories.{cat}.instances.{label}: expected a mapping")
            e["_source"] = str(path)
            for key, value in defaults.items():
                e.setdefault(key, value)
            body = e.get("body")
            if isinstance(body, dict):
                for key in BODY_PATH_KEYS:
                    if isinstance(body.get(key), str) and body[key] != "hull":
                        body[key] = _resolve(body[key], path)
    raw["colors"] = {k: {**v, "_source": str(path)} for k, v in (raw.get("colors") or {}).items()}
    raw["categories"] = raw.get("categories") or {}
    return raw


PYBULLET_DATA = "pybullet_data://"  # prefix of a path inside the installed pybullet_data


def _resolve(value: str, catalog: Path) -> str:
    if value.startswith(PYBULLET_DATA):
        import pybullet_data

        return str(Path(pybullet_data.getDataPath()) / value[len(PYBULLET_DATA):])
    return str((catalog.parent / value).resolve())


def _merge(base: dict, user: dict, user_path: str) -> dict:
    """`user` on top of `base` (both from _read): see the module docstring for the rules."""
    out = {"colors": dict(base["colors"]), "categories": dict(base["categories"])}
    for name, c in user["colors"].items():
        if name in out["colors"] and not c.get("replace"):
            raise ValueError(f"{user_path}: colors.{name}: colour exists already in "
                             f"{out['colors'][name]['_source']} (set `replace: true`)")
        out["colors"][name] = c
    for cat, c in user["categories"].items():
        where = f"{user_path}: categories.{cat}"
        if c.get("replace") and c.get("extend"):
            raise ValueError(f"{where}: `replace` and `extend` exclude each other")
        if cat not in out["categories"]:
            if c.get("extend"):
                raise ValueError(f"{where}: `extend: true` but no category {cat!r} to extend")
            out["categories"][cat] = c
        elif c.get("replace"):
            out["categories"][cat] = c
        elif c.get("extend"):
            old = out["categories"][cat]
            for label in c.get("instances") or {}:
                if label in old["instances"]:
                    raise ValueError(f"{where}.instances.{label}: duplicate instance label (also "
                                     f"in {old['_source']})")
            added = [n for n in c.get("names", []) if n not in old["names"]]
            out["categories"][cat] = {**old, **{k: v for k, v in c.items() if k not in
                                                ("names", "instances", "_source")},
                                      "names": list(old["names"]) + added,
                                      "_added_names": dict.fromkeys(added, user_path),
                                      "instances": {**old["instances"],
                                                    **(c.get("instances") or {})}}
        else:
            raise ValueError(f"{where}: category {cat!r} exists already in "
                             f"{out['categories'][cat]['_source']}; set `replace: true` to "
                             "replace it or `extend: true` to add instances to it")
    return out


def _parse(raw: dict, path: str) -> Catalog:
    colors = {}
    for name, c in raw["colors"].items():
        where = f"{c.get('_source', path)}: colors.{name}"
        colors[name] = Color(name, _vec(c["rgba"], 4, where + ".rgba"), tuple(c["names"]))

    def rgba_of(entry: dict, where: str) -> tuple:
        if "rgba" in entry:
            return _vec(entry["rgba"], 4, where + ".rgba")
        if entry.get("color") not in colors:
            raise ValueError(f"{where}: unknown colour {entry.get('color')!r}")
        return colors[entry["color"]].rgba

    def shape_of(entry: dict, where: str, rgba: tuple) -> Shape:
        if entry.get("shape") not in SHAPES:
            raise ValueError(f"{where}: shape must be one of {SHAPES}")
        size = _vec(entry["size"], 3, where + ".size")
        if min(size) <= 0:
            raise ValueError(f"{where}: sizes must be > 0")
        round_axes = {"sphere": 3, "cylinder": 2, "capsule": 2}.get(entry["shape"], 0)
        if round_axes and len(set(size[:round_axes])) != 1:
            raise ValueError(f"{where}: a {entry['shape']} needs equal diameters")
        if entry["shape"] == "capsule" and size[2] < size[0]:
            raise ValueError(f"{where}: capsule length must be >= its diameter")
        return Shape(entry["shape"], size, _vec(entry.get("pos", (0, 0, 0)), 3, where + ".pos"),
                     _vec(entry.get("euler", (0, 0, 0)), 3, where + ".euler"), rgba)

    categories, instances = {}, {}
    for cat, c in raw["categories"].items():
        labels = []
        for label, e in c["instances"].items():
            where = f"{e.get('_source', path)}: categories.{cat}.instances.{label}"
            if not re.fullmatch(re.escape(cat) + r"_\d+", label):
                raise ValueError(f"{where}: label must be '{cat}_<n>'")
            if label in instances:
                raise ValueError(f"{where}: duplicate instance label")
            ((attr_type, attr),) = e["attribute"].items()
            color = e["color"]
            rgba = rgba_of(e, where)
            if "mesh" in e["body"]:
                body = _mesh_body(e["body"], where + ".body", rgba)
            else:
                body = shape_of(e["body"], where + ".body", rgba)
            decor = tuple(shape_of(d, f"{where}.decor[{i}]", rgba_of(d, f"{where}.decor[{i}]"))
                          for i, d in enumerate(e.get("decor", [])))
            inst = Instance(
                label=label, category=cat, names=tuple(e["names"]), attribute=str(attr),
                attribute_type=str(attr_type), color=color, body=body, decor=decor,
                mass=float(e.get("mass", 0.15)),
                pose=e.get("pose", "upright"),
                friction=float(e.get("friction", 0.9)),
                rolling_friction=float(e.get("rolling_friction", 0.0)),
                spinning_friction=float(e.get("spinning_friction", 0.001)),
            )
            _check_instance(inst, where)
            instances[label] = inst
            labels.append(label)
        extra = {k: v for k, v in c.items() if k not in CATEGORY_KEYS and not k.startswith("_")}
        categories[cat] = Category(cat, tuple(c["names"]), tuple(labels), extra,
                                   everyday_names(c, f"{path}: categories.{cat}"))
    _check_names(raw, path)
    _check_exclusive_names(categories, path)
    return Catalog(colors, categories, instances, path)


def everyday_names(entry: dict, where: str) -> tuple[str, ...]:
    """The optional `everyday_names` list of a category entry (catalog.yaml header)."""
    names = entry.get("everyday_names", [])
    if not isinstance(names, list) or not all(isinstance(n, str) and n.strip() for n in names):
        raise ValueError(f"{where}.everyday_names: expected a list of non-empty names")
    return tuple(n.strip() for n in names)


def _check_exclusive_names(categories: dict[str, Category], path: str) -> None:
    """A category's `names` must mean that category alone: the referring-expression generator
    takes them as unambiguous, and only checks `everyday_names` against the whole scene."""
    for cat, c in categories.items():
        for other in categories.values():
            taken = set(other.everyday_names) | (set(other.names) if other is not c else set())
            shared = set(c.names) & taken
            if shared:
                raise ValueError(f"{path}: categories.{cat}.names {sorted(shared)} also name "
                                 f"{other.name}; list them under everyday_names of both")


def _check_names(raw: dict, path: str) -> None:
    """Each word for a colour, a category or an instance means one thing: the expression
    generator checks that an expression selects one object by key, so a name shared by two
    entries would let "the mug" fit objects of two categories."""
    claims = []  # (kind, name, entry, file that gave the name)
    for name, c in raw["colors"].items():
        claims += [("color", n, f"colors.{name}", c.get("_source", path)) for n in c["names"]]
    for cat, c in raw["categories"].items():
        added = c.get("_added_names", {})
        claims += [("object", n, f"categories.{cat}", added.get(n, c.get("_source", path)))
                   for n in c["names"]]
        for label, e in c["instances"].items():
            claims += [("object", n, f"categories.{cat}.instances.{label}",
                        e.get("_source", path)) for n in e["names"]]
    owner: dict[tuple[str, str], tuple[str, str]] = {}
    # the built-in file's names first, so a clash is reported at the user's entry
    for kind, name, entry, source in sorted(claims, key=lambda c: c[3] != path):
        key = (kind, str(name).strip().lower())
        if key in owner and owner[key][0] != entry:
            other, other_source = owner[key]
            raise ValueError(f"{source}: {entry}: the name {name!r} also names {other} "
                             f"({other_source}); names must tell entries apart")
        owner[key] = (entry, source)


MESH_BODY_KEYS = {"mesh", "scale", "texture", "collision", "euler"}


def _mesh_body(entry: dict, where: str, rgba: tuple) -> MeshBody:
    """_read_mesh_body, with the entry named in every error (URDF and mesh readers name only
    their file)."""
    try:
        return _read_mesh_body(entry, where, rgba)
    except ValueError as err:
        if str(err).startswith(where):
            raise
        raise ValueError(f"{where}: {err}") from None


def _read_mesh_body(entry: dict, where: str, rgba: tuple) -> MeshBody:
    """A MeshBody from `body: {mesh, scale, euler, texture, collision}` (paths absolute).

    mesh: OBJ / STL, or a single-link URDF whose visual (and collision) mesh is used.
    collision: a mesh file, `hull` (one convex hull of the visual mesh) or absent (the URDF's
    collision mesh, else a cached V-HACD decomposition of the visual mesh).
    """
    unknown = set(entry) - MESH_BODY_KEYS
    if unknown:
        raise ValueError(f"{where}: unknown mesh body keys {sorted(unknown)} "
                         f"(known: {sorted(MESH_BODY_KEYS)})")
    scale = entry.get("scale", 1.0)
    scale = (float(scale),) * 3 if isinstance(scale, (int, float)) else _vec(scale, 3, where)
    if min(scale) <= 0:
        raise ValueError(f"{where}: scale must be > 0")
    quat = p.getQuaternionFromEuler(_vec(entry.get("euler", (0, 0, 0)), 3, where + ".euler"))

    def existing(key: str) -> Path:
        f = Path(entry[key])
        if not f.is_file():
            raise ValueError(f"{where}.{key}: file not found: {f}")
        return f

    mesh = existing("mesh")
    collision = None
    if mesh.suffix.lower() == ".urdf":
        visual, collision = meshes.urdf_geometry(mesh)
    elif mesh.suffix.lower() in meshes.MESH_SUFFIXES:
        visual = meshes.Geometry(str(mesh))
    else:
        raise ValueError(f"{where}.mesh: {mesh.name}: expected .obj, .stl or .urdf")
    for g in (visual, collision):
        if g is None:
            continue
        if not Path(g.file).is_file():
            raise ValueError(f"{where}.mesh: {mesh.name} refers to a missing file: {g.file}")
        verts, faces = meshes.read_mesh(g.file)
        if faces == 0 or len(verts) < 4:
            raise ValueError(f"{where}.mesh: {g.file}: the mesh has no faces")
    if entry.get("collision") == "hull":
        collision = visual
    elif entry.get("collision"):
        f = existing("collision")
        if meshes.read_mesh(f)[1] == 0:
            raise ValueError(f"{where}.collision: {f}: the mesh has no faces")
        collision = meshes.Geometry(str(f), visual.scale, visual.pos, visual.quat)
    elif collision is None:
        collision = meshes.Geometry(str(meshes.convex_decomposition(visual.file)), visual.scale,
                                    visual.pos, visual.quat)
    visual, collision = visual.placed(scale, quat), collision.placed(scale, quat)
    points = collision.points()
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = -(lo + hi) / 2
    visual = visual.placed(1.0, (0, 0, 0, 1), centre)
    collision = collision.placed(1.0, (0, 0, 0, 1), centre)
    try:
        hull = meshes.convex_hull_points(points + centre)
    except ValueError as err:
        raise ValueError(f"{where}.mesh: {err}") from None
    texture = str(existing("texture")) if entry.get("texture") else ""
    if texture and Path(texture).suffix.lower() != ".png":
        raise ValueError(f"{where}.texture: expected a .png image")
    return MeshBody(visual, collision, tuple(float(v) for v in hi - lo), hull, texture,
                    (1.0, 1.0, 1.0, 1.0) if texture else rgba)


def _check_instance(inst: Instance, where: str) -> None:
    if inst.pose not in POSES:
        raise ValueError(f"{where}: pose must be one of {POSES}")
    if not inst.names:
        raise ValueError(f"{where}: needs at least one name")
    if inst.body.shape == "box" and inst.pose == "lying":
        raise ValueError(f"{where}: give boxes their rest extents directly instead of 'lying'")
    if inst.mass <= 0:
        raise ValueError(f"{where}: mass must be > 0")
    x, y, z = inst.rest_extents
    if min(x, y) > MAX_GRASP_EXTENT:
        raise ValueError(f"{where}: no horizontal extent <= {MAX_GRASP_EXTENT} m in its rest "
                         f"pose ({x:.3f} x {y:.3f} m; not graspable)")
    if z > MAX_HEIGHT:
        raise ValueError(f"{where}: taller than {MAX_HEIGHT} m ({z:.3f} m)")
    if isinstance(inst.body, MeshBody):
        # the annotator's own rule on the rest pose: a mesh needs an antipodal pair the
        # gripper spans, not only a narrow bounding box
        from crog_ros.data.grasp_annotation import mesh_candidates

        hull = inst.body.hull
        if inst.pose == "lying":  # roll 90 degrees about x, as the scene builder drops it
            hull = hull @ np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]).T
        if not mesh_candidates(hull):
            raise ValueError(f"{where}: no pair of opposite, near-vertical faces of its convex "
                             f"hull fits the gripper in its rest pose (not graspable)")


def _vec(v, n: int, where: str) -> tuple:
    if len(v) != n:
        raise ValueError(f"{where}: expected {n} numbers, got {v!r}")
    return tuple(float(x) for x in v)
