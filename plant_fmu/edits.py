"""Plant variants: an MJCF model with a few attributes edited, for asking how much an assumed part decides.

An edit is one string::

    BODY [ELEMENT] ATTR=VALUE [ATTR=VALUE ...]

- ``BODY`` is the name of a ``<body>`` of the model;
- ``ELEMENT`` (optional) is one of ``inertial``, ``geom``, ``site``: the body's own child of that tag (it must
  have exactly one); without it the edit is of the ``<body>`` element itself;
- ``VALUE`` is one or more numbers separated by spaces, as MJCF writes them (``diaginertia=0.1 0.1 0.1``);
  a word with ``=`` starts the next attribute.

The attributes that may be edited, and how many numbers each takes, are :data:`ATTRIBUTES`. One more,
``length``, is a convenience for a link that lies along a ``fromto`` geom: ``BODY length=L`` scales by
L / L0 (L0 the span of the body's one ``fromto`` geom) every position in the body's own frame: the geom's
``fromto``, the inertial's ``pos`` (the centre of mass), the sites' ``pos`` and the child bodies' ``pos``. It
changes no mass or inertia (give those as further edits). Edits apply in order.

For example, on ``free_flyer``: ``"arm1_link4 inertial mass=8"``, ``"arm1_link4 inertial diaginertia=0.2 0.2
0.2"``, ``"arm1_link4 length=0.7"``, ``"arm1_mount pos=0.375 0.35 0"``.

:func:`edited_xml` returns the edited model's text (MuJoCo compiles it, or :class:`EditError` says why not);
:func:`write_edited` writes it once per content under a cache folder, named as the model, for the FMU builder.
"""

from __future__ import annotations

import hashlib
import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco

ELEMENTS = ("inertial", "geom", "site")
# (element, attribute) → how many numbers it takes (a tuple: any of those counts); element "" is the body itself
ATTRIBUTES: dict[tuple[str, str], tuple[int, ...]] = {
    ("", "pos"): (3,), ("", "quat"): (4,),
    ("inertial", "mass"): (1,), ("inertial", "pos"): (3,), ("inertial", "diaginertia"): (3,),
    ("inertial", "fullinertia"): (6,), ("inertial", "quat"): (4,),
    ("geom", "fromto"): (6,), ("geom", "pos"): (3,), ("geom", "size"): (1, 2, 3),
    ("site", "pos"): (3,), ("site", "size"): (1, 2, 3),
}
POSITIVE = {("inertial", "mass"), ("inertial", "diaginertia"), ("geom", "size"), ("site", "size")}
LENGTH = "length"  # the convenience: (body, "length")


class EditError(ValueError):
    """An edit that cannot be applied: `edit` is the string, `reason` what is wrong with it."""

    def __init__(self, edit: str, reason: str):
        self.edit, self.reason = edit, reason
        super().__init__(f"{edit!r}: {reason}")


def _fmt(values: list[float]) -> str:
    return " ".join(repr(float(v)) for v in values)


def _parse(edit: str) -> tuple[str, str, list[tuple[str, list[float]]]]:
    """(body, element, [(attribute, numbers)]) of one edit, checked for its syntax and numbers only."""
    if not isinstance(edit, str):
        raise EditError(str(edit), "an edit is a string 'BODY [ELEMENT] ATTR=VALUE ...'")
    words = edit.split()
    if not words or "=" in words[0]:
        raise EditError(edit, "expected 'BODY [ELEMENT] ATTR=VALUE ...', starting with a body's name")
    body, rest = words[0], words[1:]
    element = ""
    if rest and "=" not in rest[0]:
        element, rest = rest[0], rest[1:]
        if element not in ELEMENTS:
            raise EditError(edit, f"unknown element {element!r}; valid: {', '.join(ELEMENTS)} (or none: the body)")
    if not rest:
        raise EditError(edit, "no ATTR=VALUE given")
    if "=" not in rest[0]:
        raise EditError(edit, f"{rest[0]!r} is not ATTR=VALUE")
    pairs: list[tuple[str, list[str]]] = []
    for word in rest:
        if "=" in word:
            attr, _, first = word.partition("=")
            pairs.append((attr, [first] if first else []))
        else:
            pairs[-1][1].append(word)
    out: list[tuple[str, list[float]]] = []
    for attr, texts in pairs:
        if (element, attr) not in ATTRIBUTES and not (element == "" and attr == LENGTH):
            valid = [a for (e, a) in ATTRIBUTES if e == element] + ([LENGTH] if element == "" else [])
            where = f"<{element}>" if element else "<body>"
            raise EditError(edit, f"unknown attribute {attr!r} of {where}; valid: {', '.join(valid)}")
        try:
            numbers = [float(t) for t in texts]
        except ValueError:
            raise EditError(edit, f"{attr}={' '.join(texts)!r} is not a list of numbers") from None
        counts = (1,) if attr == LENGTH else ATTRIBUTES[(element, attr)]
        if len(numbers) not in counts:
            want = " or ".join(str(c) for c in counts)
            raise EditError(edit, f"{attr} takes {want} number{'s' if counts != (1,) else ''}, got {len(numbers)}")
        if not all(math.isfinite(v) for v in numbers):
            raise EditError(edit, f"{attr}: every number must be finite, got {' '.join(texts)}")
        if ((element, attr) in POSITIVE or attr == LENGTH) and not all(v > 0 for v in numbers):
            raise EditError(edit, f"{attr} must be > 0, got {' '.join(texts)}")
        out.append((attr, numbers))
    return body, element, out


def _numbers(el: ET.Element, attr: str) -> list[float]:
    return [float(t) for t in el.get(attr, "").split()]


def _apply_length(edit: str, body: ET.Element, length: float) -> None:
    spans = [g for g in body.findall("geom") if g.get("fromto")]
    if len(spans) != 1:
        raise EditError(edit, f"length needs the body to have exactly one geom with fromto (it has {len(spans)})")
    a = _numbers(spans[0], "fromto")
    old = math.dist(a[:3], a[3:])
    if old <= 0:
        raise EditError(edit, "length: the body's geom has a zero span")
    scale = length / old
    spans[0].set("fromto", _fmt([v * scale for v in a]))
    for el in [*body.findall("inertial"), *body.findall("site"), *body.findall("body")]:
        if el.get("pos"):
            el.set("pos", _fmt([v * scale for v in _numbers(el, "pos")]))


def edited_xml(xml: str, edits: list[str]) -> str:
    """The text of model `xml` (MJCF text) with `edits` applied in order; EditError naming the edit that fails."""
    root = ET.fromstring(xml, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    bodies = {str(b.get("name")): b for b in root.iter("body") if b.get("name")}
    for edit in edits:
        name, element, pairs = _parse(edit)
        if name not in bodies:
            raise EditError(edit, f"unknown body {name!r}; the model's bodies: {', '.join(bodies)}")
        body = bodies[name]
        target = body
        if element:
            children = body.findall(element)
            if len(children) != 1:
                raise EditError(edit, f"body {name!r} has {len(children)} <{element}> elements of its own, not one")
            target = children[0]
        for attr, numbers in pairs:
            if attr == LENGTH:
                _apply_length(edit, body, numbers[0])
            else:
                target.set(attr, _fmt(numbers))
        text = ET.tostring(root, encoding="unicode") + "\n"
        try:  # after each edit: the one that makes the model invalid is named
            mujoco.MjModel.from_xml_string(text)
        except ValueError as exc:
            raise EditError(edit, "MuJoCo does not accept the edited model: " + " ".join(str(exc).split())) from None
    return ET.tostring(root, encoding="unicode") + "\n" if edits else xml


def write_edited(model: Path, edits: list[str], folder: Path) -> Path:
    """The edited model written (once per content) as ``folder/HASH/NAME.xml``, NAME the model's file name, so
    that an FMU built from it keeps the model identifier."""
    text = edited_xml(model.read_text(), edits)
    digest = hashlib.sha256(text.encode()).hexdigest()[:20]
    target = folder / digest / model.name
    if not target.is_file():
        target.parent.mkdir(parents=True, exist_ok=True)
        partial = target.with_name(f".{model.name}.{os.getpid()}.part")
        partial.write_text(text)
        os.replace(partial, target)  # atomic: a concurrent run reads the whole file or none
    return target
