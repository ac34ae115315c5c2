"""Counts that describe a collection of scenes (for reports and the demo)."""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence

from ilcrf_pyro.scene import Scene

SUMMARY_COLUMNS = ("source", "room_type", "scenes", "furniture", "objects", "objects_per_room",
                   "categories", "seats", "support_surfaces")


def summarize_scenes(scenes: Iterable[Scene], source: str) -> list[dict]:
    """One row per room type (plus an ``all`` row): counts of scenes, furniture, objects, ...

    ``categories`` counts distinct small-object categories; ``seats`` and
    ``support_surfaces`` count surfaces over all furniture.
    """
    groups: dict[str, list[Scene]] = defaultdict(list)
    for scene in scenes:
        groups[scene.room_type].append(scene)
        groups["all"].append(scene)
    rows = []
    for room_type in sorted(groups, key=lambda name: (name == "all", name)):
        members = groups[room_type]
        n_objects = sum(len(s.objects) for s in members)
        rows.append({
            "source": source,
            "room_type": room_type,
            "scenes": len(members),
            "furniture": sum(len(s.furniture) for s in members),
            "objects": n_objects,
            "objects_per_room": round(n_objects / len(members), 1),
            "categories": len({o.category for s in members for o in s.objects}),
            "seats": sum(len(f.seats) for s in members for f in s.furniture),
            "support_surfaces": sum(len(f.support_surfaces) for s in members for f in s.furniture),
        })
    return rows


def category_counts(scenes: Iterable[Scene]) -> Counter:
    """Number of small objects per category."""
    return Counter(o.category for s in scenes for o in s.objects)


def format_table(rows: Sequence[dict], columns: Sequence[str] = SUMMARY_COLUMNS) -> str:
    """A fixed-width text table of ``rows`` (dicts) over ``columns``."""
    cells = [[str(c) for c in columns]] + [[str(r[c]) for c in columns] for r in rows]
    widths = [max(len(row[k]) for row in cells) for k in range(len(columns))]
    lines = ["  ".join(v.rjust(w) if k > 1 else v.ljust(w)
                       for k, (v, w) in enumerate(zip(row, widths, strict=True)))
             for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
