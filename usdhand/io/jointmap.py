"""Mapping an input skeleton's joint names to the canonical hand joints (no pxr here).

Every importer (glTF/GLB, UsdSkel) names its joints differently; the rig only knows the 25
canonical joints of :data:`usdhand.anatomy.JOINT_NAMES` (``wrist``, ``thumb_cmc`` ...
``little_tip``). :func:`match_joints` finds them in a list of source names.

How names are matched
---------------------
* Only the **last path component** counts: UsdSkel joints are paths such as
  ``wrist/index_cmc/index_mp``, glTF nodes are given as ``Armature/index-finger-phalanx-proximal``;
  Maya-style ``|`` paths and ``namespace:`` prefixes (``mixamorig:RightHandIndex1``) are
  stripped too.
* Matching is **case-insensitive and ignores separators** (``-``, ``_``, ``.``, spaces), so
  ``Index-Finger-Phalanx-Proximal``, ``index_finger_phalanx_proximal`` and
  ``indexFingerPhalanxProximal`` are the same name.
* **Side tags are ignored** (and reported): prefixes ``left_``, ``right_``, ``l_``, ``r_``,
  ``lt_``, ``rt_`` (any separator), ``Left``/``Right`` glued to a capital (Mixamo ``RightHand``),
  and suffixes ``.L``, ``_R``, ``-l``, ``_left``, ``.right``, ... A bare ``l``/``r`` needs a
  separator, so ``little``/``ring`` are never mistaken for side tags.
* When the skeleton holds both hands, pass ``side="left"``/``"right"``: names tagged with the
  other side are dropped. A canonical joint that still matches several source joints is an error
  (never a silent guess).

Accepted spellings (:data:`DEFAULT_ALIASES`), per digit ``<f>`` in index/middle/ring/little
(``pinky`` is accepted everywhere for ``little``):

============== ============================ ==================================================
canonical      WebXR / OpenXR               DCC conventions
============== ============================ ==================================================
``wrist``      ``wrist``                    ``hand`` (Mixamo ``RightHand``, Blender ``hand.R``,
                                            Unreal ``hand_r``), ``hand_wrist``
``thumb_cmc``  ``thumb-metacarpal``         ``thumb1`` (Mixamo ``HandThumb1``), ``thumb.01``,
                                            ``thumb_01``
``thumb_mp``   ``thumb-phalanx-proximal``   ``thumb2``, ``thumb.02``
``thumb_ip``   ``thumb-phalanx-distal``     ``thumb3``, ``thumb.03``
``thumb_tip``  ``thumb-tip``                ``thumb4``, ``thumb.04``, ``thumb_end``
``<f>_cmc``    ``<f>-finger-metacarpal``    ``<f>_metacarpal``, ``palm.01`` .. ``palm.04``
                                            (Blender Rigify: index .. little)
``<f>_mp``     ``<f>-finger-phalanx-        ``<f>1`` (Mixamo ``HandIndex1``), ``<f>.01``,
               proximal``                   ``f_<f>.01`` (Rigify), ``<f>_01`` (Unreal)
``<f>_pip``    ``...-phalanx-intermediate`` ``<f>2``, ``<f>.02``
``<f>_dip``    ``...-phalanx-distal``       ``<f>3``, ``<f>.03``
``<f>_tip``    ``<f>-finger-tip``           ``<f>4``, ``<f>.04``, ``<f>_end``
============== ============================ ==================================================

The canonical names themselves are always accepted, as are the OpenXR / Unity XR Hands names
(``IndexMetacarpal``, ``IndexProximal``, ``IndexIntermediate``, ``IndexDistal``, ``IndexTip``,
``ThumbMetacarpal``, ``ThumbProximal``, ``ThumbDistal``, ``ThumbTip``). Finger numbering follows
Mixamo, Rigify and Unreal: for the four fingers ``01``/``1`` is the proximal phalanx (the MP
joint), for the thumb ``01``/``1`` is the metacarpal (the CMC joint). Rigs whose numbering
differs (for example ``index.00`` for the metacarpal) need a joint-map file.

Joint-map files (``usdhand rig --joint-map FILE``)
--------------------------------------------------
A JSON object from canonical joint names to the input's joint names::

    {
      "wrist":    "Hand",
      "index_mp": "Hand/Index1",
      "index_pip": "Hand/Index1/Index2",
      "thumb_tip": "ThumbEnd"
    }

* Keys must be canonical names (:data:`usdhand.anatomy.JOINT_NAMES`); an unknown key is an
  error naming the file and the key.
* A value is either a **full joint path** (exact, case-sensitive, as the file spells it: a
  UsdSkel joint token, or the glTF node path ``Parent/Child``) or a **joint name** (matched on the
  last path component, exactly first, then case-insensitively). A value that matches nothing, or
  a bare name matching several joints, is an error.
* The file only needs the joints the automatic matching gets wrong or misses; the others are
  still matched by :data:`DEFAULT_ALIASES`. An override takes its source joint away from any
  canonical joint that matched it automatically.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

from usdhand.anatomy import FINGERS, JOINT_NAMES
from usdhand.errors import UsdhandError
from usdhand.io.confine import read_regular

__all__ = [
    "DEFAULT_ALIASES",
    "brief_list",
    "detect_side",
    "load_joint_map",
    "match_joints",
    "missing_joints",
    "resolve_name",
    "split_side",
]

_FINGER_SPELLINGS: dict[str, tuple[str, ...]] = {
    "index": ("index",),
    "middle": ("middle",),
    "ring": ("ring",),
    "little": ("little", "pinky"),
}
_WEBXR_PART = {"cmc": "metacarpal", "mp": "phalanx-proximal", "pip": "phalanx-intermediate",
               "dip": "phalanx-distal", "tip": "tip"}
_OPENXR_PART = {"cmc": "metacarpal", "mp": "proximal", "pip": "intermediate", "dip": "distal",
                "tip": "tip", "ip": "distal"}
_FINGER_NUMBER = {"mp": 1, "pip": 2, "dip": 3, "tip": 4}
_THUMB_NUMBER = {"cmc": 1, "mp": 2, "ip": 3, "tip": 4}
_THUMB_WEBXR = {"cmc": "thumb-metacarpal", "mp": "thumb-phalanx-proximal",
                "ip": "thumb-phalanx-distal", "tip": "thumb-tip"}


def _build_aliases() -> dict[str, list[str]]:
    aliases: dict[str, list[str]] = {"wrist": ["wrist", "hand", "hand_wrist", "wrist_joint"]}
    for part, num in _THUMB_NUMBER.items():
        names = [f"thumb_{part}", _THUMB_WEBXR[part], f"thumb_{_OPENXR_PART[part]}",
                 f"hand_thumb{num}", f"thumb{num}", f"thumb.{num:02d}", f"thumb_{num:02d}"]
        if part == "tip":
            names += ["thumb_end"]
        aliases[f"thumb_{part}"] = names
    for k, finger in enumerate(FINGERS[1:]):
        for part in ("cmc", "mp", "pip", "dip", "tip"):
            names = [f"{finger}_{part}"]
            for sp in _FINGER_SPELLINGS[finger]:
                names += [f"{sp}-finger-{_WEBXR_PART[part]}", f"{sp}_{_OPENXR_PART[part]}"]
                if part == "cmc":
                    names += [f"{sp}_finger_metacarpal"]
                else:
                    n = _FINGER_NUMBER[part]
                    names += [f"hand_{sp}{n}", f"{sp}{n}", f"{sp}.{n:02d}", f"f_{sp}.{n:02d}",
                              f"{sp}_{n:02d}", f"finger_{sp}.{n:02d}"]
                if part == "tip":
                    names += [f"{sp}_end", f"{sp}_finger_tip"]
            if part == "cmc":
                names += [f"palm.{k + 1:02d}"]
            aliases[f"{finger}_{part}"] = list(dict.fromkeys(names))
    return aliases


DEFAULT_ALIASES: dict[str, list[str]] = _build_aliases()
"""Canonical joint name -> accepted spellings (compared case- and separator-insensitively,
after side tags are removed). Extend a copy and pass it as ``aliases=`` to :func:`match_joints`
to support a new convention; one-off rigs are better served by a joint-map file."""

_SIDE_WORDS = {"left": "left", "l": "left", "lt": "left", "lft": "left",
               "right": "right", "r": "right", "rt": "right", "rgt": "right"}
_SEP = r"[_\-. ]"
_PREFIX_RE = re.compile(rf"^(left|right|lft|rgt|lt|rt|l|r){_SEP}+(?=.)", re.IGNORECASE)
_CAMEL_PREFIX_RE = re.compile(r"^(Left|Right|LEFT|RIGHT)(?=[A-Z0-9_])")
# at most 8 separators before a suffix tag: an unbounded run would make the search quadratic
# in the name's length
_SUFFIX_RE = re.compile(rf"(?<=.){_SEP}{{1,8}}(left|right|lft|rgt|lt|rt|l|r)$", re.IGNORECASE)
_CAMEL_SUFFIX_RE = re.compile(r"(?<=[a-z0-9])(Left|Right)$")
_PATH_SEP = re.compile(r"[/|]")
_MAX_NAME = 256
MAX_JOINT_MAP_BYTES = 1 << 20
"""Largest joint-map file read (1 MiB; one has 25 entries)."""
_NON_KEY = re.compile(r"[^a-z0-9]")


def brief_list(items, k: int = 12) -> str:
    """A list for a one-line message: the first ``k`` items (each cut to 80 characters) and,
    when there are more, how many there are in all (a hostile file may hold thousands)."""
    items = list(items)
    head = ", ".join(repr(str(x)[:80]) for x in items[:k])
    return f"[{head}{f', ... ({len(items)} in all)' if len(items) > k else ''}]"


def _last_component(name: str) -> str:
    """The joint's own name: last component of ``/`` or ``|`` paths, without a ``ns:`` prefix."""
    name = str(name)
    if "/" not in name and "|" not in name and ":" not in name:  # the common case, fast
        return name
    last = _PATH_SEP.split(name.rstrip("/|"))[-1]
    return last.rsplit(":", 1)[-1]


def split_side(name: str) -> tuple[str, str | None]:
    """``(name without side tags, "left"/"right"/None)`` for one joint name (last component).

    >>> split_side("mixamorig:RightHandIndex1")
    ('HandIndex1', 'right')
    >>> split_side("f_index.01.L")
    ('f_index.01', 'left')
    """
    return _split_core(_last_component(name))


def _split_core(core: str) -> tuple[str, str | None]:
    """:func:`split_side` of a last path component."""
    if len(core) > _MAX_NAME:  # no joint spelling is this long: not worth the regexes
        return core, None
    sides: set[str] = set()
    for rx in (_PREFIX_RE, _CAMEL_PREFIX_RE, _SUFFIX_RE, _CAMEL_SUFFIX_RE):
        m = rx.search(core)
        if m:
            sides.add(_SIDE_WORDS[m.group(1).lower()])
            core = core[: m.start()] + core[m.end():]
    if len(sides) > 1:
        return core, None
    return core, (sides.pop() if sides else None)


def _key(name: str) -> str:
    return _NON_KEY.sub("", name.lower())


def _alias_index(aliases: dict[str, list[str]]) -> dict[str, str]:
    index: dict[str, str] = {}
    for canon, names in aliases.items():
        if canon not in JOINT_NAMES:
            raise ValueError(f"joint aliases: unknown canonical joint {canon!r}")
        for n in list(names) + [canon]:
            k = _key(n)
            if index.get(k, canon) != canon:
                raise ValueError(f"joint aliases: spelling {n!r} is claimed by both "
                                 f"{index[k]!r} and {canon!r}")
            index[k] = canon
    return index


_DEFAULT_INDEX = _alias_index(DEFAULT_ALIASES)

_WORD_SIDE_RE = re.compile(r"(?:^|[^A-Za-z])([Ll]eft|[Rr]ight|LEFT|RIGHT)(?=[^a-z]|$)")


def detect_side(names) -> str | None:
    """Side declared by a set of names (joint, node, mesh or file names), or None.

    A name votes through its side tags (:func:`split_side`) or a ``left``/``right`` word in it
    (``webxr-generic-hand-right``, ``LeftHandMesh``). Returns a side only when all votes agree.
    """
    votes: set[str] = set()
    for name in names:
        if not name:
            continue
        _, side = split_side(name)
        if side is None:
            last = _last_component(name)
            last = re.sub(r"\.[A-Za-z0-9]+$", "", last) if "." in last else last
            for m in _WORD_SIDE_RE.finditer(last):
                votes.add(m.group(1).lower())
        else:
            votes.add(side)
    return votes.pop() if len(votes) == 1 else None


def resolve_name(value: str, source_names: list[str], canon: str = "joint",
                 origin: str = "skeleton") -> int:
    """Index of the source joint a joint-map value names (full path, else unique last name)."""
    value = str(value)
    exact = [i for i, n in enumerate(source_names) if n == value]
    if not exact:
        exact = [i for i, n in enumerate(source_names) if n.strip("/") == value.strip("/")]
    if len(exact) == 1:
        return exact[0]
    last = _last_component(value)
    for same in (lambda a, b: a == b, lambda a, b: a.lower() == b.lower()):
        hits = [i for i, n in enumerate(source_names) if same(_last_component(n), last)]
        if len(hits) == 1:
            return hits[0]
        if len(hits) > 1:
            raise UsdhandError(f"{origin}: joint map value {value!r} for {canon!r} matches "
                            f"several joints: {brief_list(source_names[i] for i in hits)}; "
                            "give the full joint path")
    raise UsdhandError(f"{origin}: joint map value {value!r} for {canon!r} matches no joint "
                    f"of the skeleton (joints: {brief_list(source_names)})")


def match_joints(source_names, side: str | None = None, overrides: dict | None = None,
                 aliases: dict[str, list[str]] | None = None,
                 origin: str = "skeleton", only=None) -> dict[str, int]:
    """Map canonical joint names to indices into ``source_names``.

    Parameters
    ----------
    source_names : the input's joint names or paths (UsdSkel joint tokens, glTF node paths).
    side : ``"left"``/``"right"`` to drop joints tagged with the other side (skeletons holding
        both hands); None accepts any tag but refuses ambiguous matches.
    overrides : canonical name -> source name or full path (see the module doc), applied on
        top of the automatic matching.
    aliases : replaces :data:`DEFAULT_ALIASES`.
    origin : what to name in error messages (a file, a prim path).
    only : restrict the automatic matching to these canonical joints (others are not looked
        for, so ambiguities among them are not errors).

    Returns
    -------
    dict canonical name -> source index, for the joints found (missing ones are absent; see
    :func:`missing_joints`). Raises ValueError on ambiguity or a bad override.
    """
    names = [str(n) for n in source_names]
    if side not in (None, "left", "right"):
        raise ValueError(f"side must be 'left', 'right' or None, not {side!r}")
    index = _DEFAULT_INDEX if aliases is None else _alias_index(aliases)
    candidates: dict[str, list[int]] = {}
    for i, n in enumerate(names):
        last = _last_component(n)
        core, tag = _split_core(last)
        if side is not None and tag is not None and tag != side:
            continue
        canon = index.get(_key(core)) or index.get(_key(last))
        if canon is not None and (only is None or canon in only):
            candidates.setdefault(canon, []).append(i)
    result: dict[str, int] = {}
    for canon, hits in candidates.items():
        if len(hits) > 1:
            tags = {split_side(names[i])[1] for i in hits}
            hint = (" (both hands are present: pass side='left' or 'right')"
                    if {"left", "right"} <= tags else "")
            raise UsdhandError(f"{origin}: canonical joint {canon!r} matches several joints: "
                            f"{brief_list(names[i] for i in hits)}{hint}; use a joint map "
                            "to choose")
        result[canon] = hits[0]
    if overrides:
        taken: dict[int, str] = {}
        for canon, value in overrides.items():
            if canon not in JOINT_NAMES:
                raise UsdhandError(f"{origin}: joint map key {canon!r} is not a canonical joint "
                                f"(expected one of {list(JOINT_NAMES)})")
            i = resolve_name(value, names, canon, origin)
            if i in taken:
                raise UsdhandError(f"{origin}: joint map gives joint {names[i]!r} to both "
                                f"{taken[i]!r} and {canon!r}")
            taken[i] = canon
        for i, canon in taken.items():
            for other in [c for c, j in result.items() if j == i and c not in overrides]:
                del result[other]
            result[canon] = i
    return {c: result[c] for c in JOINT_NAMES if c in result}


def missing_joints(mapping: dict[str, int]) -> list[str]:
    """Canonical joints absent from a :func:`match_joints` result, in canonical order."""
    return [c for c in JOINT_NAMES if c not in mapping]


def load_joint_map(path) -> dict[str, str]:
    """Read a joint-map JSON file (format in the module doc) into ``{canonical: source}``."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file")
    try:
        text = read_regular(p, str(p), limit=MAX_JOINT_MAP_BYTES).decode("utf-8")
        data = json.loads(text)
    except UnicodeDecodeError:
        raise UsdhandError(f"{p}: not a JSON joint map (not UTF-8 text)") from None
    except json.JSONDecodeError as exc:
        raise UsdhandError(f"{p}: not a JSON joint map ({exc})") from None
    except RecursionError:
        raise UsdhandError(f"{p}: not a JSON joint map (nested too deeply)") from None
    if not isinstance(data, dict):
        raise UsdhandError(f"{p}: a joint map must be a JSON object "
                        f"{{canonical joint: source joint}}, not {type(data).__name__}")
    out: dict[str, str] = {}
    for key, value in data.items():
        if key not in JOINT_NAMES:
            raise UsdhandError(f"{p}: unknown canonical joint {key!r} "
                            f"(expected one of {', '.join(JOINT_NAMES)})")
        if not isinstance(value, str) or not value.strip():
            raise UsdhandError(f"{p}: joint map value for {key!r} must be a non-empty string "
                            f"(a joint name or path), not {value!r}")
        out[key] = value.strip()
    return out
