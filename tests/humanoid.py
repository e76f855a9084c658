"""A known humanoid motion written as BVH in many conventions, and a plain reference reader.

Used by the BVH convention, joint-role and fuzz tests. Nothing here uses dancegraph: the
writer and the reader are independent of the code under test (scipy does the rotations).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

# (role, parent role, offset in metres, Y up, facing +Z, left = +X)
BODY = [
    ("hips", None, (0.0, 0.95, 0.0)),
    ("spine", "hips", (0.0, 0.10, 0.0)),
    ("chest", "spine", (0.0, 0.22, 0.0)),
    ("neck", "chest", (0.0, 0.18, 0.0)),
    ("head", "neck", (0.0, 0.07, 0.01)),
    ("left_clavicle", "chest", (0.03, 0.14, 0.0)),
    ("left_shoulder", "left_clavicle", (0.15, 0.0, 0.0)),
    ("left_elbow", "left_shoulder", (0.30, 0.0, 0.0)),
    ("left_wrist", "left_elbow", (0.25, 0.0, 0.0)),
    ("right_clavicle", "chest", (-0.03, 0.14, 0.0)),
    ("right_shoulder", "right_clavicle", (-0.15, 0.0, 0.0)),
    ("right_elbow", "right_shoulder", (-0.30, 0.0, 0.0)),
    ("right_wrist", "right_elbow", (-0.25, 0.0, 0.0)),
    ("left_hip", "hips", (0.09, -0.05, 0.0)),
    ("left_knee", "left_hip", (0.0, -0.42, 0.0)),
    ("left_ankle", "left_knee", (0.0, -0.41, 0.0)),
    ("left_toe", "left_ankle", (0.0, -0.06, 0.12)),
    ("right_hip", "hips", (-0.09, -0.05, 0.0)),
    ("right_knee", "right_hip", (0.0, -0.42, 0.0)),
    ("right_ankle", "right_knee", (0.0, -0.41, 0.0)),
    ("right_toe", "right_ankle", (0.0, -0.06, 0.12)),
]
END_SITES = {"head": (0.0, 0.18, 0.0), "left_wrist": (0.08, 0.0, 0.0),
             "right_wrist": (-0.08, 0.0, 0.0), "left_toe": (0.0, 0.0, 0.05),
             "right_toe": (0.0, 0.0, 0.05)}
# Standing height of the rest pose: head end site over the lowest foot point.
STATURE = (0.95 + 0.10 + 0.22 + 0.18 + 0.07 + 0.18) - (0.95 - 0.05 - 0.42 - 0.41 - 0.06)

_SIDES = {"left": ("Left", "l", "L", "l"), "right": ("Right", "r", "R", "r")}


def names(style: str, rng: np.random.Generator | None = None) -> dict[str, str]:
    """Joint name per role in an exporter's style."""
    if style == "random":
        rng = rng or np.random.default_rng(0)
        abc = np.array(list("qwxzkvjbgtpy"))
        return {r: "".join(rng.choice(abc, 7)) + str(k) for k, (r, _, _) in enumerate(BODY)}
    table = {
        "mixamo": {"hips": "Hips", "spine": "Spine", "chest": "Spine2", "neck": "Neck",
                   "head": "Head", "clavicle": "{L}Shoulder", "shoulder": "{L}Arm",
                   "elbow": "{L}ForeArm", "wrist": "{L}Hand", "hip": "{L}UpLeg",
                   "knee": "{L}Leg", "ankle": "{L}Foot", "toe": "{L}ToeBase"},
        "daz": {"hips": "hip", "spine": "abdomen", "chest": "chest", "neck": "neck",
                "head": "head", "clavicle": "{l}Collar", "shoulder": "{l}Shldr",
                "elbow": "{l}ForeArm", "wrist": "{l}Hand", "hip": "{l}Thigh",
                "knee": "{l}Shin", "ankle": "{l}Foot", "toe": "{l}Toe"},
        "bandai": {"hips": "Hips", "spine": "Spine", "chest": "Chest", "neck": "Neck",
                   "head": "Head", "clavicle": "Shoulder_{S}", "shoulder": "UpperArm_{S}",
                   "elbow": "LowerArm_{S}", "wrist": "Hand_{S}", "hip": "UpperLeg_{S}",
                   "knee": "LowerLeg_{S}", "ankle": "Foot_{S}", "toe": "Toes_{S}"},
        "unreal": {"hips": "pelvis", "spine": "spine_01", "chest": "spine_03",
                   "neck": "neck_01", "head": "head", "clavicle": "clavicle_{s}",
                   "shoulder": "upperarm_{s}", "elbow": "lowerarm_{s}", "wrist": "hand_{s}",
                   "hip": "thigh_{s}", "knee": "calf_{s}", "ankle": "foot_{s}",
                   "toe": "ball_{s}"},
        "unity": {"hips": "Hips", "spine": "Spine", "chest": "Chest", "neck": "Neck",
                  "head": "Head", "clavicle": "{L}Shoulder", "shoulder": "{L}UpperArm",
                  "elbow": "{L}LowerArm", "wrist": "{L}Hand", "hip": "{L}UpperLeg",
                  "knee": "{L}LowerLeg", "ankle": "{L}Foot", "toe": "{L}Toes"},
        "cmu": {"hips": "root", "spine": "lowerback", "chest": "thorax", "neck": "lowerneck",
                "head": "head", "clavicle": "{l}clavicle", "shoulder": "{l}humerus",
                "elbow": "{l}radius", "wrist": "{l}wrist", "hip": "{l}femur",
                "knee": "{l}tibia", "ankle": "{l}foot", "toe": "{l}toes"},
    }[style]
    out = {}
    for role, _, _ in BODY:
        if "_" in role:
            side, part = role.split("_", 1)
            big, small, cap, _low = _SIDES[side]
            out[role] = table[part].format(L=big, l=small, S=cap, s=small)
        else:
            out[role] = table[role]
    if style == "mixamo":
        out = {r: "mixamorig:" + n for r, n in out.items()}
    return out


def known_motion(n: int = 60, seed: int = 0, fps: float = 30.0) -> dict:
    """A walking-ish standing motion: world rotations of each role (scipy) and root path.

    Returns a dict with ``local`` (role → Rotation of n frames, parent-relative, in the
    standing Y-up frame) and ``root`` (n, 3) metres.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fps
    local = {}
    for k, (role, _, _) in enumerate(BODY):
        arm = any(p in role for p in ("shoulder", "elbow", "wrist", "clavicle"))
        amp = np.deg2rad(30.0 if arm else 8.0)
        ph = rng.uniform(0, 2 * np.pi, 3)
        fr = rng.uniform(0.3, 1.2, 3)
        ang = amp * np.sin(2 * np.pi * fr[None] * t[:, None] + ph[None])
        if role == "hips":
            ang[:, 2] += 0.6 * t  # a slow turn about Y (ZXY: the third angle)
        local[role] = Rotation.from_euler("ZXY", ang)
        del k
    root = np.stack([0.4 * t, 0.95 + 0.02 * np.sin(4 * t), 0.9 * t], axis=1)
    return {"local": local, "root": root, "fps": fps, "n": n}


def world_positions(km: dict) -> dict[str, np.ndarray]:
    """Known world positions (metres, Y up) of every role and end site."""
    g: dict[str, Rotation] = {}
    p: dict[str, np.ndarray] = {}
    for role, parent, off in BODY:
        if parent is None:
            g[role] = km["local"][role]
            p[role] = km["root"]
        else:
            g[role] = g[parent] * km["local"][role]
            p[role] = p[parent] + g[parent].apply(np.array(off))
    for role, off in END_SITES.items():
        p[role + "_end"] = p[role] + g[role].apply(np.array(off))
    return p


_Q_REST = {"y": Rotation.identity(), "x": Rotation.from_euler("z", -90, degrees=True)}
_TO_Z = Rotation.from_euler("x", 90, degrees=True)  # Y-up -> Z-up: (x, y, z) -> (x, -z, y)


def write_bvh(km: dict, *, style: str = "mixamo", unit: float = 0.01, up: str = "y",
              rest: str = "y", six: bool = False, static_root: bool = False,
              order: str = "ZXY", joint_names: dict[str, str] | None = None) -> str:
    """The BVH text of the known motion in a convention.

    Parameters
    ----------
    unit : metres per file unit.
    up : "y" or "z": the file's up axis.
    rest : "y" (rest pose standing) or "x" (the rest pose lies along +X; the joint
        rotations compensate, as in the Bandai Namco files).
    six : six channels on every joint.
    static_root : a root joint ``joint_Root`` at the origin that never moves; the travel is
        in its child.
    """
    nm = joint_names or names(style)
    n = km["n"]
    world_fix = _TO_Z if up == "z" else Rotation.identity()
    q = _Q_REST[rest]
    lines = ["HIERARCHY"]
    cols: list[np.ndarray] = []
    children: dict[str, list[str]] = {}
    for role, parent, _ in BODY:
        children.setdefault(parent or "", []).append(role)
    off_of = {r: np.array(o) for r, _, o in BODY}
    pos_names = ["Xposition", "Yposition", "Zposition"]
    rot_names = [f"{a}rotation" for a in order]

    def vec(v: np.ndarray) -> np.ndarray:
        return world_fix.apply(v) / unit

    def emit(role: str, depth: int, is_root: bool) -> None:
        ind = "  " * depth
        lines.append(f"{ind}{'ROOT' if is_root else 'JOINT'} {nm[role]}")
        lines.append(ind + "{")
        if role == "hips":
            o = vec(np.array([0.0, 0.9, 0.0])) if static_root else np.zeros(3)
        else:
            o = vec(q.apply(off_of[role]))
        lines.append(f"{ind}  OFFSET {' '.join(f'{v:.10g}' for v in o)}")
        has_pos = role == "hips" or six
        ch = (pos_names if has_pos else []) + rot_names
        lines.append(f"{ind}  CHANNELS {len(ch)} {' '.join(ch)}")
        # local rotation in the file: world-fix conjugated; rest-fix as in the docstring
        loc = km["local"][role]
        if role == "hips":
            loc = world_fix * loc * q.inv() * world_fix.inv()
        else:
            loc = world_fix * q * loc * q.inv() * world_fix.inv()
        eul = loc.as_euler(order, degrees=True)
        if has_pos:
            if role == "hips":
                cols.append(vec(km["root"]))
            else:
                cols.append(np.tile(o, (n, 1)))
        cols.append(eul)
        for c in children.get(role, []):
            emit(c, depth + 1, False)
        if role in END_SITES:
            e = vec(q.apply(np.array(END_SITES[role])))
            lines.append(f"{ind}  End Site")
            lines.append(f"{ind}  {{")
            lines.append(f"{ind}    OFFSET {' '.join(f'{v:.10g}' for v in e)}")
            lines.append(f"{ind}  }}")
        lines.append(ind + "}")

    if static_root:
        lines += ["ROOT joint_Root", "{", "  OFFSET 0 0 0",
                  "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"]
        cols.append(np.zeros((n, 6)))
        emit("hips", 1, False)
        lines.append("}")
    else:
        emit("hips", 0, True)
    data = np.concatenate(cols, axis=1)
    lines += ["MOTION", f"Frames: {n}", f"Frame Time: {1.0 / km['fps']:.10g}"]
    lines += [" ".join(f"{v:.12g}" for v in row) for row in data]
    return "\n".join(lines) + "\n"


def reference_read(text: str) -> tuple[list[str], np.ndarray]:
    """A plain BVH reader: joint names (End Sites as ``<parent>_end``) and world positions
    ``[F, J, 3]`` in file units and axes. Position channels replace the offset."""
    toks = text.split()
    i = 0
    names_: list[str] = []
    parents: list[int] = []
    offsets: list[np.ndarray] = []
    chans: list[list[str]] = []
    stack: list[int] = []
    while toks[i] != "MOTION":
        t = toks[i]
        if t in ("ROOT", "JOINT"):
            names_.append(toks[i + 1])
            parents.append(stack[-1] if stack else -1)
            i += 2
        elif t == "End":
            names_.append(names_[stack[-1]] + "_end")
            parents.append(stack[-1])
            chans.append([])
            i += 2
        elif t == "{":
            stack.append(len(names_) - 1)
            i += 1
        elif t == "}":
            stack.pop()
            i += 1
        elif t == "OFFSET":
            offsets.append(np.array([float(v) for v in toks[i + 1:i + 4]]))
            i += 4
        elif t == "CHANNELS":
            k = int(toks[i + 1])
            chans.append(toks[i + 2:i + 2 + k])
            i += 2 + k
        else:
            i += 1
    n = int(toks[i + 2])
    width = sum(len(c) for c in chans)
    data = np.array(toks[i + 6:i + 6 + n * width], dtype=float).reshape(n, width)
    pos = np.zeros((n, len(names_), 3))
    glob: list[Rotation] = []
    c0 = 0
    for j, ch in enumerate(chans):
        t = np.tile(offsets[j], (n, 1))
        rot_axes, rot_vals = "", []
        for k, c in enumerate(ch):
            if c.endswith("position"):
                t[:, "XYZ".index(c[0])] = data[:, c0 + k]
            else:
                rot_axes += c[0]
                rot_vals.append(data[:, c0 + k])
        c0 += len(ch)
        loc = (Rotation.from_euler(rot_axes, np.stack(rot_vals, 1), degrees=True)
               if rot_axes else Rotation.identity(n))
        if parents[j] < 0:
            pos[:, j] = t
            glob.append(loc)
        else:
            pos[:, j] = pos[:, parents[j]] + glob[parents[j]].apply(t)
            glob.append(glob[parents[j]] * loc)
    return names_, pos
