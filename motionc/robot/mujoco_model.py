"""The robot's model as a MuJoCo `MjSpec`: an MJCF as it is, a URDF through MuJoCo's URDF importer.

For a URDF, every link stays a body (`fusestatic` off: body names are the link names Pinocchio's
frames carry), mesh files are resolved like ROS does (`package://PKG/path`: the nearest folder
named PKG above the model, or a PKG folder beside one; other paths relative to the model), and a
geom whose mesh MuJoCo cannot read (missing, a format it has no decoder for such as COLLADA `.dae`,
or a file it rejects) is left out, said so in a note: that link is then not checked for contact.
Links without mass or inertia (URDF allows them, MuJoCo does not for moving bodies) get MuJoCo's
`boundmass` / `boundinertia` floor (`MIN_MASS`, `MIN_INERTIA`), and an inertia tensor that is not
positive definite (rounding in a small link's tensor) its eigenvalues raised to that floor, said so.
"""

from __future__ import annotations

import re
from pathlib import Path

from motionc.errors import MotioncError

MESH_FORMATS = (".stl", ".obj", ".msh")  # what MuJoCo decodes without plugins
MIN_MASS, MIN_INERTIA = 1e-4, 1e-9  # kg, kg m^2: the floor for massless URDF links
MAX_REJECTED = 200  # compile attempts that each drop a mesh MuJoCo rejected


def resolve_mesh(name: str, model_file: Path) -> Path | None:
    """The file a URDF mesh reference names (`package://PKG/rest`, `file://`, or relative), or None."""
    if name.startswith("package://"):
        pkg, _, rest = name[len("package://"):].partition("/")
        for d in model_file.resolve().parents:
            for c in ([d / rest] if d.name == pkg else []) + [d / pkg / rest]:
                if c.is_file():
                    return c
        return None
    p = Path(name[len("file://"):] if name.startswith("file://") else name)
    p = p if p.is_absolute() else model_file.parent / p
    return p if p.is_file() else None


def _repair_inertia(body) -> bool:
    """Raise a full inertia tensor's eigenvalues to MIN_INERTIA where one is not positive; True if changed."""
    import numpy as np

    f = np.asarray(body.fullinertia, dtype=float)
    if not np.all(np.isfinite(f)):
        return False
    inertia = np.array([[f[0], f[3], f[4]], [f[3], f[1], f[5]], [f[4], f[5], f[2]]])
    w, v = np.linalg.eigh(inertia)
    if w.min() > 0:
        return False
    fixed = (v * np.maximum(w, MIN_INERTIA)) @ v.T
    body.fullinertia = [fixed[0, 0], fixed[1, 1], fixed[2, 2], fixed[0, 1], fixed[0, 2], fixed[1, 2]]
    return True


def _drop_mesh(spec, mesh) -> int:
    """Delete `mesh` and the geoms using it; the number of geoms deleted."""
    gone = [g for g in spec.geoms if g.meshname == mesh.name]
    for g in gone:
        spec.delete(g)
    spec.delete(mesh)
    return len(gone)


def mujoco_spec(model_file: str | Path) -> tuple[object, list[str]]:
    """(spec, notes) of an MJCF or URDF model (module docstring); raises MotioncError naming the file."""
    import mujoco as mj

    model_file = Path(model_file)
    try:
        spec = mj.MjSpec.from_file(str(model_file))
    except Exception as exc:  # MuJoCo raises ValueError with its parser's message
        raise MotioncError(f"MuJoCo cannot read the model: {str(exc).strip().splitlines()[0]}", model_file) from None
    if model_file.suffix.lower() != ".urdf":
        return spec, []
    spec.compiler.fusestatic = False
    light = [b.name for b in spec.bodies if b.joints and b.mass < MIN_MASS]
    bad_inertia = [b.name for b in spec.bodies if _repair_inertia(b)]
    spec.compiler.boundmass, spec.compiler.boundinertia = MIN_MASS, MIN_INERTIA
    spec.compiler.balanceinertia = bool(bad_inertia)  # the raised tensor may miss the triangle inequality
    dropped: dict[str, int] = {}
    for mesh in list(spec.meshes):
        path = resolve_mesh(mesh.file, model_file)
        if path is None or path.suffix.lower() not in MESH_FORMATS:
            why = "not found" if path is None else f"no MuJoCo decoder for {path.suffix}"
            dropped[why] = dropped.get(why, 0) + _drop_mesh(spec, mesh)
        else:
            mesh.file = str(path)
    for _ in range(MAX_REJECTED):  # meshes MuJoCo rejects when it decodes them (e.g. an empty STL)
        try:
            spec.compile()
            break
        except Exception as exc:
            msg = str(exc)
            bad = [m for m in spec.meshes if m.file and m.file in msg]
            if not bad:
                raise MotioncError(f"MuJoCo cannot build the model: {msg.strip().splitlines()[0]}",
                                   model_file) from None
            why = "rejected by MuJoCo: " + re.sub(r"\s+in STL file.*|'.*", "", msg.strip().splitlines()[0]).strip()
            dropped[why] = dropped.get(why, 0) + _drop_mesh(spec, bad[0])
    notes = [f"{n} URDF geom(s) left out of the MuJoCo model, their mesh {why} (those links are not "
             "checked for contact; docs/robots.md)" for why, n in dropped.items() if n]
    if bad_inertia:
        notes.append(f"{len(bad_inertia)} URDF link(s) whose inertia is not positive definite ({bad_inertia[0]}, ...): "
                     f"eigenvalues raised to {MIN_INERTIA:g} kg m^2 in MuJoCo")
    if light:
        notes.append(f"{len(light)} URDF link(s) without mass ({light[0]}, ...) given {MIN_MASS:g} kg in MuJoCo")
    return spec, notes
