"""Reading a robot description file (MJCF or URDF) for coreach: parsed by MuJoCo with every
element given a stable name and none left with a name coreach reserves for its own (``hand``,
``ee``, ...: :func:`safe_name`), mesh files made absolute, a URDF's speed limits (which MuJoCo
drops) read from the XML, and the kinematic chain from the base to the end effector found.

Errors are :class:`ConfigurationError` naming the file and the element.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco

from coreach.exceptions import ConfigurationError

__all__ = ["safe_name"]


def description_error(path: Path, element: str, value: object, expected: str) -> ConfigurationError:
    return ConfigurationError(f"{path}: {element}", value, expected)


#: Names coreach gives its own elements of an arm (``<arm>/base``, ``<arm>/hand``, ...): an
#: element of the file with one of them gets a trailing ``_`` (:func:`safe_name`).
_RESERVED = {"base", "hand", "finger_left", "finger_right", "ee", "flange", "palm", "hand_col"}


def safe_name(name: str) -> str:
    """The name an element of the file has in the cell (reserved names get a trailing ``_``)."""
    return f"{name}_" if name in _RESERVED else name


def read_spec(path: Path) -> mujoco.MjSpec:
    """Parse ``path``, give every unnamed body and geom a stable name, rename reserved ones."""
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except (ValueError, RuntimeError) as exc:
        raise description_error(path, "file", str(exc).strip(), "an MJCF or URDF file MuJoCo can read") from exc
    for k, body in enumerate(spec.bodies[1:], start=1):
        body.name = safe_name(body.name) if body.name else f"body{k}"
    for site in spec.sites:
        site.name = safe_name(site.name)
    for joint in spec.joints:
        joint.name = safe_name(joint.name)
    for body in spec.bodies:
        for k, geom in enumerate(body.geoms):
            geom.name = safe_name(geom.name) if geom.name else f"{body.name}_geom{k}"
    _resolve_meshes(spec, path)
    return spec


def _resolve_meshes(spec: mujoco.MjSpec, path: Path) -> None:
    """Make mesh file names absolute: relative to the file (and its meshdir), as MuJoCo does for
    the file alone, so that the arm can be attached to a cell compiled elsewhere."""
    base = path.parent
    meshdir = base / (spec.meshdir or "")
    for mesh in spec.meshes:
        if not mesh.file:
            continue
        name = mesh.file.replace("package://", "")
        candidates = [meshdir / name, base / name]
        parts = Path(name).parts
        # package://<pkg>/meshes/x.stl: the package folder is usually this file's or a parent.
        candidates += [base / Path(*parts[k:]) for k in range(1, len(parts))]
        candidates += [base.parent / Path(*parts[k:]) for k in range(1, len(parts))]
        found = next((c for c in candidates if c.is_file()), None)
        if found is None:
            found = next(iter(sorted(base.rglob(Path(name).name))), None)
        if found is None:
            raise description_error(path, f"mesh {mesh.name!r}", mesh.file, "a mesh file relative to the file")
        mesh.file = str(found.resolve())


def urdf_speed_limits(path: Path) -> dict[str, float]:
    """``<limit velocity=...>`` of each URDF joint [rad/s or m/s] (MuJoCo does not keep them)."""
    if path.suffix.lower() != ".urdf":
        return {}
    out: dict[str, float] = {}
    root = ET.parse(path).getroot()
    for joint in root.iter("joint"):
        limit = joint.find("limit")
        if limit is not None and limit.get("velocity") is not None:
            try:
                out[str(joint.get("name"))] = float(limit.get("velocity", "nan"))
            except ValueError:
                continue
    return out


def base_to_hand_chain(spec: mujoco.MjSpec, path: Path, ee: str, base_body: str | None) -> tuple[str, str, list]:
    """The ee's kind and body, and the bodies from the base (exclusive) down to the ee body."""
    ee = safe_name(ee)
    base_body = safe_name(base_body) if base_body is not None else None
    site = next((s for s in spec.sites if s.name == ee), None)
    body = next((b for b in spec.bodies if b.name == ee), None)
    if site is not None:
        kind, ee_body = "site", site.parent
    elif body is not None and body.name != "world":
        kind, ee_body = "body", body
    else:
        raise description_error(path, "ee", ee, "the name of a site or a body in the file")
    path_bodies = []
    b = ee_body
    while b is not None and b.name != "world" and b.name != base_body:
        path_bodies.append(b)
        b = b.parent
    if base_body is None:
        root = path_bodies[-1].name if path_bodies else ee_body.name
        path_bodies = path_bodies[:-1]
    else:
        if not any(x.name == base_body for x in spec.bodies):
            raise description_error(path, "base_body", base_body, "the name of a body in the file")
        if b is None or b.name != base_body:
            raise description_error(
                path,
                "base_body",
                base_body,
                f"a body above the end effector {ee!r} (the chain from base to ee does not connect)",
            )
        root = base_body
    return kind, root, list(reversed(path_bodies))
