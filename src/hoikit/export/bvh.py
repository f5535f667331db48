"""BVH motion files: write and read skeleton animations (Biovision Hierarchy).

The format (Biovision BVH, as described by Meredith and Maddock, "Motion capture file formats
explained", 2001) is text in two parts::

    HIERARCHY
    ROOT wrist
    {
        OFFSET 0.000000 0.000000 0.000000
        CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
        JOINT index1
        {
            OFFSET 0.086000 -0.000400 -0.024000
            CHANNELS 3 Zrotation Xrotation Yrotation
            ...
                End Site
                {
                    OFFSET ...
                }
        }
    }
    MOTION
    Frames: 2
    Frame Time: 0.03333333
    <one line per frame: every joint's channel values, in the order the joints appear above>

Conventions of this module:

* **Offsets** are a joint's rest position relative to its parent, in the parent's frame, which at
  rest is aligned with the world (as MANO's joint frames are). Lengths are written as given
  (hoikit: metres; Blender's BVH importer with Scale 1 keeps them metres).
* **Rotations** are written as ``Zrotation Xrotation Yrotation`` in degrees: the local rotation is
  ``R = Rz(z) @ Rx(x) @ Ry(y)``, each channel about the axes already rotated by the channels before
  it (the usual reading, Blender's included; :func:`hoikit.geometry.euler_to_matrix` with
  ``order="ZXY"``). Any order and channel subset is read.
* A joint's **position channels** replace its OFFSET as its translation: for the root they are its
  world position per frame (Blender's importer and exporter read them so); files written here give
  the root an OFFSET of zero, so readers that add the OFFSET to the position agree.
* Forward kinematics: ``G_j = G_parent(j) @ [R_j | t_j]`` with ``t_j`` the OFFSET (or the position
  channels), the root's parent the world.

Numbers are written with 6 decimals (1 micrometre, 1e-6 degree); a file this module writes reads
back and writes again byte for byte (:meth:`BVHMotion.write`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..geometry.rotations import axis_angle_to_matrix, matrix_to_euler
from ..jobs.files import atomic_write_bytes

__all__ = [
    "BVHMotion", "BVHPose", "BVHFormatError", "ROTATION_CHANNELS", "POSITION_CHANNELS",
    "bvh_from_rotations", "write_bvh", "read_bvh", "bvh_forward_kinematics", "check_tree",
]

#: Rotation channels written for every joint (intrinsic Z, then X, then Y; degrees).
ROTATION_CHANNELS: tuple[str, ...] = ("Zrotation", "Xrotation", "Yrotation")
#: Position channels written for the root.
POSITION_CHANNELS: tuple[str, ...] = ("Xposition", "Yposition", "Zposition")
_CANON = {c.lower(): c for c in ROTATION_CHANNELS + POSITION_CHANNELS}
_DECIMALS = 6


class BVHFormatError(ValueError):
    """A BVH file that cannot be parsed; the message names the file and line."""


def check_tree(parents, num_joints: int | None = None, name: str = "parents") -> tuple[int, ...]:
    """Validate a kinematic tree given as parent indices.

    Args:
        parents: (J,) parent index of each joint, -1 for the one root.
        num_joints: the expected J, or None.
        name: the argument's name, for the error message.

    Returns:
        ``parents`` as a tuple of ints.

    Raises:
        ValueError: not exactly one root, an index out of range, or a cycle.
    """
    try:
        p = tuple(int(x) for x in parents)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be a sequence of joint indices (-1 for the root), got {parents!r}") from e
    J = len(p)
    if num_joints is not None and J != num_joints:
        raise ValueError(f"{name} has {J} entries but there are {num_joints} joints")
    roots = [j for j, q in enumerate(p) if q == -1]
    if len(roots) != 1:
        raise ValueError(f"{name} is not a tree: it needs exactly one root (parent -1), found {len(roots)} ({roots})")
    bad = [(j, q) for j, q in enumerate(p) if q != -1 and not 0 <= q < J or q == j]
    if bad:
        raise ValueError(f"{name} is not a tree: joint {bad[0][0]} has parent {bad[0][1]} (must be -1 or another joint in [0, {J}))")
    for j in range(J):  # every joint must reach the root
        seen, k = set(), j
        while p[k] != -1:
            if k in seen:
                raise ValueError(f"{name} is not a tree: joint {j} is on a cycle ({sorted(seen)})")
            seen.add(k)
            k = p[k]
    return p


@dataclass
class BVHMotion:
    """A BVH file's content, values as in the file.

    Attributes:
        names: (J,) joint names, in the file's (depth-first) order.
        parents: (J,) parent index of each joint, -1 for the root; a parent precedes its children.
        offsets: (J, 3) float64 OFFSET of each joint (file units; hoikit writes metres).
        channels: (J,) the channel names of each joint, in the file's order.
        end_sites: joint index -> (3,) OFFSET of its End Site (at most one per joint).
        frame_time: seconds per frame (> 0).
        motion: (T, C) float64 channel values, one row per frame (degrees, file units).
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_sites: dict[int, np.ndarray]
    frame_time: float
    motion: np.ndarray
    _starts: tuple[int, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        J = len(self.names)
        self.parents = check_tree(self.parents, J)
        if _depth_first(self.parents) != list(range(J)):
            raise ValueError("parents must list the joints depth-first (each joint's subtree right after it, "
                             "as a BVH file does); bvh_from_rotations reorders any tree")
        for n in self.names:
            if not isinstance(n, str) or not n or any(c.isspace() for c in n) or n in "{}":
                raise ValueError(f"joint names must be non-empty words without spaces, got {n!r}")
        if len(set(self.names)) != J:
            dup = sorted({n for n in self.names if self.names.count(n) > 1})
            raise ValueError(f"joint names must be unique, repeated: {dup}")
        self.offsets = np.asarray(self.offsets, dtype=np.float64)
        if self.offsets.shape != (J, 3) or not np.isfinite(self.offsets).all():
            raise ValueError(f"offsets must be finite (J, 3) = ({J}, 3), got shape {self.offsets.shape}")
        if len(self.channels) != J:
            raise ValueError(f"channels must list {J} joints' channels, got {len(self.channels)}")
        chans = []
        for j, cs in enumerate(self.channels):
            canon = tuple(_CANON.get(str(c).lower(), "") for c in cs)
            if "" in canon or len(set(canon)) != len(canon):
                raise ValueError(f"joint {self.names[j]!r} has channels {tuple(cs)}; each of {tuple(_CANON.values())} may appear once")
            chans.append(canon)
        self.channels = tuple(chans)
        self.end_sites = {int(k): np.asarray(v, dtype=np.float64).reshape(3) for k, v in sorted(self.end_sites.items())}
        if any(not 0 <= k < J for k in self.end_sites):
            raise ValueError(f"end_sites keys must be joint indices in [0, {J}), got {sorted(self.end_sites)}")
        if not (math.isfinite(self.frame_time) and self.frame_time > 0):
            raise ValueError(f"frame_time must be > 0 seconds (fps > 0), got {self.frame_time}")
        C = sum(len(c) for c in self.channels)
        self.motion = np.asarray(self.motion, dtype=np.float64).reshape(-1, C) if C else np.zeros((len(self.motion), 0))
        if not np.isfinite(self.motion).all():
            raise ValueError("motion contains NaN or inf")
        self._starts = tuple(np.cumsum([0] + [len(c) for c in self.channels])[:-1].tolist())

    # ------------------------------------------------------------------ metadata
    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def channel_values(self, joint: int) -> np.ndarray:
        """(T, n) the values of joint ``joint``'s channels, in its channel order."""
        s = self._starts[joint]
        return self.motion[:, s:s + len(self.channels[joint])]

    def rest_joints(self) -> np.ndarray:
        """(J, 3) rest positions: the offsets accumulated from the root (the root at its OFFSET)."""
        out = np.zeros((len(self.names), 3))
        for j, p in enumerate(self.parents):
            out[j] = self.offsets[j] + (out[p] if p >= 0 else 0.0)
        return out

    # ------------------------------------------------------------------ motion
    def local_rotations(self) -> np.ndarray:
        """(T, J, 3, 3) float64 local rotation of each joint: the product of its rotation
        channels in their listed order (identity for a joint without rotation channels)."""
        T, J = self.num_frames, len(self.names)
        out = np.broadcast_to(np.eye(3), (T, J, 3, 3)).copy()
        axis = {"Xrotation": 0, "Yrotation": 1, "Zrotation": 2}
        for j, cs in enumerate(self.channels):
            vals = self.channel_values(j)
            rot = [(axis[c], vals[:, i]) for i, c in enumerate(cs) if c in axis]
            if not rot:
                continue
            R = torch.eye(3, dtype=torch.float64).expand(T, 3, 3)
            for a, deg in rot:  # R = R_1 @ R_2 @ ... in the listed order
                aa = torch.zeros(T, 3, dtype=torch.float64)
                aa[:, a] = torch.as_tensor(np.radians(deg))
                R = R @ axis_angle_to_matrix(aa)
            out[:, j] = R.numpy()
        return out

    def local_translations(self) -> np.ndarray:
        """(T, J, 3) float64 translation of each joint in its parent's frame: its OFFSET, with
        the axes it has position channels for replaced by their values."""
        T = self.num_frames
        out = np.broadcast_to(self.offsets, (T, len(self.names), 3)).copy()
        axis = {"Xposition": 0, "Yposition": 1, "Zposition": 2}
        for j, cs in enumerate(self.channels):
            vals = self.channel_values(j)
            for i, c in enumerate(cs):
                if c in axis:
                    out[:, j, axis[c]] = vals[:, i]
        return out

    def forward_kinematics(self) -> "BVHPose":
        """World joint positions and rotations per frame (see :func:`bvh_forward_kinematics`)."""
        return bvh_forward_kinematics(self)

    def to_text(self) -> str:
        """The file's text (what :meth:`write` writes)."""
        return _format(self)

    def write(self, path: str | Path) -> Path:
        """Write the file atomically (temporary file, then rename)."""
        return atomic_write_bytes(path, self.to_text().encode("ascii"))


@dataclass
class BVHPose:
    """Forward kinematics of a :class:`BVHMotion`.

    Attributes:
        joints: (T, J, 3) world joint positions (file units).
        rotations: (T, J, 3, 3) world joint rotations.
        end_sites: (T, E, 3) world End Site positions, in the order of ``end_site_joints``.
        end_site_joints: (E,) the joint each End Site hangs from.
    """

    joints: np.ndarray
    rotations: np.ndarray
    end_sites: np.ndarray
    end_site_joints: tuple[int, ...]


def bvh_forward_kinematics(motion: BVHMotion) -> BVHPose:
    """``G_j = G_parent @ [R_j | t_j]`` per frame (float64), with the conventions of this module.

    Args:
        motion: a :class:`BVHMotion`.

    Returns:
        :class:`BVHPose`.
    """
    R = motion.local_rotations()
    t = motion.local_translations()
    T, J = R.shape[:2]
    G = np.empty_like(R)
    P = np.empty((T, J, 3))
    for j, p in enumerate(motion.parents):
        if p < 0:
            G[:, j], P[:, j] = R[:, j], t[:, j]
        else:
            G[:, j] = G[:, p] @ R[:, j]
            P[:, j] = np.einsum("tab,tb->ta", G[:, p], t[:, j]) + P[:, p]
    ends = tuple(motion.end_sites)
    E = np.stack([np.einsum("tab,b->ta", G[:, j], motion.end_sites[j]) + P[:, j] for j in ends], 1) if ends else np.zeros((T, 0, 3))
    return BVHPose(joints=P, rotations=G, end_sites=E, end_site_joints=ends)


# ----------------------------------------------------------------------------- from arrays
def _array(x, name: str, shape: tuple) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != len(shape) or any(s is not None and s != g for s, g in zip(shape, a.shape)):
        want = "(" + ", ".join("T" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or inf")
    return a


def _depth_first(parents: tuple[int, ...]) -> list[int]:
    children = {j: [] for j in range(len(parents))}
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    order, stack = [], [parents.index(-1)]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children[j]))
    return order


def bvh_from_rotations(
    rest_joints, parents, local_rotations, root_positions, fps: float, names,
    end_sites: dict[int, object] | None = None,
) -> BVHMotion:
    """A :class:`BVHMotion` from a skeleton's rest pose and per-frame local rotations.

    Args:
        rest_joints: (J, 3) rest positions of the joints (world; hoikit: metres); the OFFSETs are
            their differences along the tree, the root's OFFSET is ``rest_joints[root]``.
        parents: (J,) parent of each joint, -1 for the one root (any order: the file lists the
            joints depth-first, children in index order).
        local_rotations: (T, J, 3, 3) rotation of each joint relative to its parent (the
            root's: relative to the world), rest frames aligned with the world.
        root_positions: (T, 3) world position of the root per frame (its position channels).
        fps: frames per second (> 0).
        names: (J,) unique joint names without spaces.
        end_sites: optional joint index -> (3,) rest position (world) of an End Site below it
            (fingertips, say).

    Returns:
        :class:`BVHMotion` with ``ZXY`` rotation channels in degrees.

    Raises:
        ValueError: a wrong shape, NaN, a ``parents`` that is not a tree, ``fps <= 0``, bad names.
    """
    if not (isinstance(fps, (int, float, np.floating)) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a frame rate > 0, got {fps!r}")
    rest = _array(rest_joints, "rest_joints", (None, 3))
    J = rest.shape[0]
    par = check_tree(parents, J)
    R = _array(local_rotations, "local_rotations", (None, J, 3, 3))
    T = R.shape[0]
    if T < 1:
        raise ValueError("local_rotations must hold at least one frame, got T = 0")
    if np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max() > 1e-4 or (np.linalg.det(R) < 0).any():
        raise ValueError("local_rotations must be rotation matrices (orthonormal, determinant +1)")
    root = _array(root_positions, "root_positions", (T, 3))
    names = tuple(str(n) for n in names)
    if len(names) != J:
        raise ValueError(f"names must hold {J} joint names, got {len(names)}")
    order = _depth_first(par)
    new = {old: i for i, old in enumerate(order)}
    offsets = np.stack([rest[j] - (rest[par[j]] if par[j] >= 0 else 0.0) for j in order])
    ends = {}
    for j, pos in (end_sites or {}).items():
        if not 0 <= int(j) < J:
            raise ValueError(f"end_sites keys must be joint indices in [0, {J}), got {j}")
        ends[new[int(j)]] = _array(pos, f"end_sites[{j}]", (3,)) - rest[int(j)]
    euler = matrix_to_euler(torch.as_tensor(R[:, order]), "ZXY").numpy()  # (T, J, 3) radians
    deg = np.degrees(euler)
    cols = [np.concatenate([root, deg[:, 0]], 1)] + [deg[:, i] for i in range(1, J)]
    channels = (POSITION_CHANNELS + ROTATION_CHANNELS,) + (ROTATION_CHANNELS,) * (J - 1)
    return BVHMotion(
        names=tuple(names[j] for j in order), parents=tuple(-1 if par[j] < 0 else new[par[j]] for j in order),
        offsets=offsets, channels=channels, end_sites=ends, frame_time=1.0 / float(fps), motion=np.concatenate(cols, 1),
    )


def write_bvh(
    path: str | Path, rest_joints, parents, local_rotations, root_positions, fps: float, names,
    end_sites: dict[int, object] | None = None,
) -> BVHMotion:
    """Write a BVH file (atomically) from a skeleton and per-frame local rotations.

    The arguments are those of :func:`bvh_from_rotations`; returns the :class:`BVHMotion` written.
    """
    motion = bvh_from_rotations(rest_joints, parents, local_rotations, root_positions, fps, names, end_sites)
    motion.write(path)
    return motion


# ----------------------------------------------------------------------------- text
def _num(v: float) -> str:
    s = f"{v:.{_DECIMALS}f}"
    return s[1:] if s[0] == "-" and not s.strip("-0.") else s


def _format(m: BVHMotion) -> str:
    children = {j: [] for j in range(len(m.names))}
    for j, p in enumerate(m.parents):
        if p >= 0:
            children[p].append(j)
    lines = ["HIERARCHY"]

    def joint(j: int, depth: int) -> None:
        ind = "\t" * depth
        lines.append(f"{ind}{'ROOT' if m.parents[j] < 0 else 'JOINT'} {m.names[j]}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}\tOFFSET " + " ".join(_num(v) for v in m.offsets[j]))
        lines.append(f"{ind}\tCHANNELS {len(m.channels[j])}" + "".join(" " + c for c in m.channels[j]))
        for c in children[j]:
            joint(c, depth + 1)
        if j in m.end_sites:
            lines.extend([f"{ind}\tEnd Site", f"{ind}\t{{", f"{ind}\t\tOFFSET " + " ".join(_num(v) for v in m.end_sites[j]), f"{ind}\t}}"])
        lines.append(f"{ind}}}")

    joint(0, 0)
    lines += ["MOTION", f"Frames: {m.num_frames}", f"Frame Time: {m.frame_time:.8f}"]
    lines += [" ".join(_num(v) for v in row) for row in m.motion]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- reading
def read_bvh(path: str | Path) -> BVHMotion:
    """Read a BVH file (one ROOT; any channel order; End Sites).

    Args:
        path: the ``.bvh`` file.

    Returns:
        :class:`BVHMotion` with the file's values.

    Raises:
        FileNotFoundError: no such file.
        BVHFormatError: the text is not a valid BVH file; the message names the line.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"BVH file not found: {path}")
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError as e:
        raise BVHFormatError(f"{path}: not a text file ({e}); expected a BVH file starting with HIERARCHY") from e
    return _parse(text.splitlines(), str(path))


def _parse(lines: list[str], src: str) -> BVHMotion:
    tokens = []  # (line number, token) of the HIERARCHY part
    motion_line = None
    for n, line in enumerate(lines, 1):
        if line.strip() == "MOTION":
            motion_line = n
            break
        tokens += [(n, t) for t in line.split()]
    pos = 0

    def err(msg: str, n: int | None = None) -> BVHFormatError:
        n = n if n is not None else (tokens[pos][0] if pos < len(tokens) else (motion_line or len(lines)))
        return BVHFormatError(f"{src} line {n}: {msg}")

    def take(what: str) -> tuple[int, str]:
        nonlocal pos
        if pos >= len(tokens):
            raise err(f"the hierarchy ends early, expected {what}")
        pos += 1
        return tokens[pos - 1]

    def expect(word: str) -> None:
        n, t = take(f"'{word}'")
        if t != word:
            raise err(f"expected '{word}', got '{t}'", n)

    def number(what: str) -> float:
        n, t = take(what)
        try:
            v = float(t)
        except ValueError:
            raise err(f"expected a number ({what}), got '{t}'", n) from None
        if not math.isfinite(v):
            raise err(f"{what} is {t}", n)
        return v

    names, parents, offsets, channels, ends = [], [], [], [], {}

    def joint(parent: int) -> None:
        _, name = take("a joint name")
        j = len(names)
        names.append(name)
        parents.append(parent)
        expect("{")
        expect("OFFSET")
        offsets.append([number("OFFSET x"), number("OFFSET y"), number("OFFSET z")])
        expect("CHANNELS")
        n, t = take("the channel count")
        if not t.isdigit() or int(t) > 6:
            raise err(f"expected a channel count 0-6 after CHANNELS, got '{t}'", n)
        cs = []
        for _ in range(int(t)):
            n, c = take("a channel name")
            if c.lower() not in _CANON:
                raise err(f"unknown channel '{c}' (expected one of {', '.join(_CANON.values())})", n)
            cs.append(_CANON[c.lower()])
        channels.append(tuple(cs))
        while True:
            n, t = take("JOINT, End Site or '}'")
            if t == "JOINT":
                joint(j)
            elif t == "End":
                expect("Site")
                expect("{")
                expect("OFFSET")
                if j in ends:
                    raise err(f"joint '{name}' has a second End Site", n)
                ends[j] = [number("End Site x"), number("End Site y"), number("End Site z")]
                expect("}")
            elif t == "}":
                return
            else:
                raise err(f"expected JOINT, End Site or '}}' in joint '{name}', got '{t}'", n)

    expect("HIERARCHY")
    expect("ROOT")
    joint(-1)
    if pos < len(tokens):
        n, t = tokens[pos]
        raise err("a second ROOT (several skeletons in one file) is not supported" if t == "ROOT" else f"expected MOTION, got '{t}'", n)
    if motion_line is None:
        raise err("no MOTION section", len(lines))

    def header(n: int, prefix: str, what: str) -> str:
        if n > len(lines):
            raise err(f"the file ends before '{prefix}'", len(lines))
        line = lines[n - 1].strip()
        if not line.startswith(prefix):
            raise err(f"expected '{prefix} <{what}>', got '{line}'", n)
        return line[len(prefix):].strip()

    t = header(motion_line + 1, "Frames:", "number of frames")
    if not t.isdigit():
        raise err(f"expected the number of frames after 'Frames:', got '{t}'", motion_line + 1)
    T = int(t)
    t = header(motion_line + 2, "Frame Time:", "seconds")
    try:
        frame_time = float(t)
    except ValueError:
        frame_time = float("nan")
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise err(f"Frame Time must be a number of seconds > 0, got '{t}'", motion_line + 2)
    C = sum(len(c) for c in channels)
    rows = []
    for n in range(motion_line + 3, len(lines) + 1):
        parts = lines[n - 1].split()
        if not parts:
            continue
        if len(rows) == T:
            raise err(f"more frame lines than 'Frames: {T}' says", n)
        if len(parts) != C:
            raise err(f"frame {len(rows)} has {len(parts)} values, the hierarchy has {C} channels", n)
        try:
            row = [float(v) for v in parts]
        except ValueError:
            bad = next(v for v in parts if not _is_float(v))
            raise err(f"frame {len(rows)}: '{bad}' is not a number", n) from None
        if not all(math.isfinite(v) for v in row):
            raise err(f"frame {len(rows)} holds NaN or inf", n)
        rows.append(row)
    if len(rows) != T:
        raise err(f"the file ends after {len(rows)} of the {T} frames 'Frames:' announces", len(lines))
    try:
        return BVHMotion(names=tuple(names), parents=tuple(parents), offsets=np.array(offsets, dtype=np.float64).reshape(-1, 3),
                         channels=tuple(channels), end_sites=ends, frame_time=frame_time,
                         motion=np.array(rows, dtype=np.float64).reshape(T, C))
    except ValueError as e:
        raise BVHFormatError(f"{src}: {e}") from e


def _is_float(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False
