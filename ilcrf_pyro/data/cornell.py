"""Loader for the real Cornell RGB-D indoor-scene segment features (Koppula et al., NIPS 2011).

Only the per-segment features survive (no point clouds); they are what the ILCRF
paper's Table 2 is computed on: 17 classes per room, 4-fold cross-validation by scene.

Data layout (``root`` is the folder holding ``labels.txt``; read-only, never written)::

    labels.txt                    raw label vocabulary; line number = raw label id (1-based)
    home/ and office/
        data_nodefeats.txt        '#name' header lines, '@DATA', then one tab-separated row
                                  per segment: scene_number segment_number raw_label f1 .. f52
        labelmap.txt              'raw_label class_id' pairs -> the 17 evaluation classes
        objectmap.txt             one line per object: class ids that are parts of it
    home/svmstruct/
        datas_<scene>.txt         header 'N E K NUM_ASSOC'; N node lines
                                  'class seg_id 1:v .. 520:v'; E directed edge lines
                                  'class1 class2 seg1 seg2 1:v .. 430:v'
        fold{1..4}.test           the scene files of each original test fold

Conventions of the objects built here:

- Scenes are ordered by scene number, the segments of a scene by segment id; every
  per-segment array of a :class:`CornellScene` shares that order.
- Classes are referred to by *class index* ``k = class_id - 1`` in ``0..16``; segments
  whose raw label is not in ``labelmap.txt`` are kept with label ``-1``
  (:data:`UNEVALUATED`) and ``evaluated == False``.
- Class names: a class takes the name of the raw label mapped to it that is most
  frequent among the room's segments (ties: the lower raw id), e.g. home class 1 (raw
  ``wall`` 213 segments and ``window`` 22) is ``"wall"``; all mapped raw ids are kept in
  :attr:`CornellDataset.class_raw_labels`.
- The svm-struct files (home only) list exactly the evaluated segments, with the same
  classes as ``labelmap.txt`` gives (the loader checks both). Their binned node
  features are placed at the segment's row of a ``(S, 520)`` array; rows of unevaluated
  segments are NaN. Binned column ``10 j + b`` (0-based) is stump ``b`` of raw feature
  ``j`` (``data_nodefeats`` column order): the 10 bits are non-decreasing in ``b`` and
  their count falls as the raw value rises (checked in the tests).
- Edges (svm-struct: segments closer than 0.15 m) are ``(E, 2)`` indices into the scene's
  segment arrays, kept directed and in file order: the edge features are directional
  (every reversed pair differs somewhere in 0-based columns 320..429); the first
  ``num_assoc`` columns are the associative ones.
- Folds (:attr:`CornellDataset.fold_scheme`): home uses the original ``fold{k+1}.test``
  as fold ``k`` (``"original"``); office, which has no original split, takes its scenes
  in ascending order and cuts them into 4 contiguous blocks of near-equal size, as the
  home folds are (office: 6 scenes each; ``"contiguous"``).
  :meth:`CornellDataset.shuffled` gives a random split by scene instead
  (``"shuffled:<seed>"``), for repeated cross-validation.
- All arrays are read-only so that datasets and the folds built from them can share them;
  copy one (``np.array(a)``, ``torch.tensor(a)``) to modify it.

Quirks of the data:

- The ``#name`` headers differ by room: home appends ``0`` (``HAvg0``), office not (``HAvg``).
- Home scenes 1 and 21 each hold one edge without its reverse (scene 1: 9 -> 5, line 513;
  scene 21: 7 -> 5, line 109), though the README says both directions are present; the
  edge lists are kept as they are (481 and 91 edges).
- Scene numbers have gaps (home lacks 7, 9, 10, 12, 16, 20; office lacks 23); fold files
  have CRLF line endings; ``labels.txt`` holds both ``coffeeMug`` and ``cofeeMug``.

Malformed input raises ``ValueError`` whose message starts ``<file path>:<line number>:``
(1-based) where one line is at fault; a missing file raises ``FileNotFoundError``.
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ilcrf_pyro.checks import check_int

ROOMS = ("home", "office")
ROOT_ENV_VAR = "ILCRF_CORNELL_ROOT"
NUM_CLASSES = 17
NUM_FOLDS = 4
NUM_NODE_FEATURES = 52
NUM_BINNED_NODE_FEATURES = 520
NUM_EDGE_FEATURES = 430
#: Label of a segment whose raw label is outside the 17 evaluation classes.
UNEVALUATED = -1

_ID_COLUMNS = 3  # scene_number, segment_number, raw_label
_NODE_HEAD = 2  # class seg_id
_EDGE_HEAD = 4  # class1 class2 seg1 seg2
_ROOMS_WITH_SVMSTRUCT = ("home",)
_UNSIGNED_INT = re.compile(r"[0-9]+")
_FOLD_ENTRY = re.compile(r"datas_([0-9]+)\.txt")
# Row ids are stored as floats in data_nodefeats; above this they could not be exact.
_MAX_ID = 2**31


@dataclass(frozen=True, eq=False)
class CornellScene:
    """One scanned scene: its S segments and, for home, its svm-struct graph of E edges.

    Attributes:
        scene: scene number (as in the files).
        segment_ids: ``(S,)`` int64, ascending segment numbers.
        node_features: ``(S, 52)`` float64 raw features, columns as
            :attr:`CornellDataset.feature_names`.
        raw_labels: ``(S,)`` int64 raw label ids (1-based lines of ``labels.txt``).
        raw_label_names: ``S`` raw label names.
        labels: ``(S,)`` int64 class index in ``0..16``, or ``-1`` if not evaluated.
        binned_node_features: home: ``(S, 520)`` float64 0/1 stumps, NaN rows for
            unevaluated segments; office: None.
        edges: home: ``(E, 2)`` int64 directed (source, target) segment indices into
            the arrays above; office: None.
        edge_features: home: ``(E, 430)`` float64 0/1 stumps; office: None.
        num_assoc: home: number of leading associative edge feature columns; office: None.
    """

    scene: int
    segment_ids: np.ndarray
    node_features: np.ndarray
    raw_labels: np.ndarray
    raw_label_names: tuple[str, ...]
    labels: np.ndarray
    binned_node_features: np.ndarray | None = None
    edges: np.ndarray | None = None
    edge_features: np.ndarray | None = None
    num_assoc: int | None = None

    @property
    def evaluated(self) -> np.ndarray:
        """``(S,)`` bool: the segment is in one of the 17 classes."""
        return self.labels != UNEVALUATED

    @property
    def num_segments(self) -> int:
        """S, the number of segments."""
        return len(self.segment_ids)

    @property
    def num_evaluated(self) -> int:
        """Number of segments in the 17 classes."""
        return int(np.count_nonzero(self.evaluated))


@dataclass(frozen=True, eq=False)
class CornellDataset:
    """All scenes of one room with the class vocabulary and the 4 cross-validation folds.

    Attributes:
        room: ``"home"`` or ``"office"``.
        root: the data folder it was read from.
        feature_names: the 52 raw feature names (``#name`` lines less the 3 id columns).
        raw_label_names: the raw vocabulary; raw id ``r`` is ``raw_label_names[r - 1]``.
        class_ids: ``(17,)`` int64 original class ids ``1..17``; index = class index.
        class_names: 17 readable names (see the module notes).
        class_raw_labels: per class index, the raw label ids mapped to it (ascending).
        object_groups: per ``objectmap.txt`` line, the class indices that are parts of
            one object (single-class lines included).
        scenes: the scenes, ascending scene number.
        folds: 4 lists of scene numbers (each ascending); fold ``k`` is the test set of
            split ``k``.
        fold_scheme: how ``folds`` were made: ``"original"`` (home's ``fold*.test``),
            ``"contiguous"`` (office: blocks of scene numbers) or ``"shuffled:<seed>"``
            (:meth:`shuffled`).
    """

    room: str
    root: Path
    feature_names: tuple[str, ...]
    raw_label_names: tuple[str, ...]
    class_ids: np.ndarray
    class_names: tuple[str, ...]
    class_raw_labels: tuple[tuple[int, ...], ...]
    object_groups: list[tuple[int, ...]]
    scenes: list[CornellScene]
    folds: list[list[int]]
    fold_scheme: str = "original"

    def __len__(self) -> int:
        return len(self.scenes)

    def __iter__(self) -> Iterator[CornellScene]:
        return iter(self.scenes)

    @property
    def num_segments(self) -> int:
        """Segments over all scenes."""
        return sum(scene.num_segments for scene in self.scenes)

    @property
    def num_evaluated(self) -> int:
        """Segments in the 17 classes over all scenes."""
        return sum(scene.num_evaluated for scene in self.scenes)

    @property
    def class_counts(self) -> np.ndarray:
        """``(17,)`` int64 evaluated segments per class index."""
        labels = np.concatenate([scene.labels for scene in self.scenes])
        return np.bincount(labels[labels != UNEVALUATED], minlength=NUM_CLASSES)

    @property
    def same_object(self) -> np.ndarray:
        """``(17, 17)`` bool: both class indices are parts of one object (diagonal True)."""
        mask = np.eye(NUM_CLASSES, dtype=bool)
        for group in self.object_groups:
            mask[np.ix_(group, group)] = True
        return mask

    def shuffled(self, seed: int) -> CornellDataset:
        """The same scenes with a random 4-fold split by scene: the scene numbers in the
        order of a permutation drawn from ``seed`` (``numpy.random.default_rng``), dealt
        round robin into the folds, so fold sizes differ by at most one scene. Same seed,
        same folds; the scenes and their arrays are shared, not copied.

        Scenes that follow each other in number may be views of one room: contiguous
        folds keep such a group in one test fold, a shuffled split mostly spreads it
        over training and test. Repeating the cross-validation over several seeds
        measures how much a row owes to its one split.
        """
        seed = check_int("seed", seed, 0, f"CornellDataset.shuffled ({self.room})")
        order = np.random.default_rng(seed).permutation([s.scene for s in self.scenes])
        folds = [sorted(order[k::NUM_FOLDS].tolist()) for k in range(NUM_FOLDS)]
        return dataclasses.replace(self, folds=folds, fold_scheme=f"shuffled:{seed}")

    def split(self, fold: int) -> tuple[list[CornellScene], list[CornellScene]]:
        """(train, test) scenes of cross-validation split ``fold`` in ``0..3``.

        The test scenes are those of ``folds[fold]``, the training scenes all others;
        both lists are in ascending scene number.
        """
        if not isinstance(fold, int | np.integer) or not 0 <= fold < NUM_FOLDS:
            raise ValueError(f"fold must be an integer in 0..{NUM_FOLDS - 1}, got {fold!r}")
        test = set(self.folds[fold])
        return ([s for s in self.scenes if s.scene not in test],
                [s for s in self.scenes if s.scene in test])


def load_cornell(room: str, root: str | os.PathLike | None = None) -> CornellDataset:
    """Read one room (``"home"`` or ``"office"``) of the Cornell RGB-D features.

    ``root`` is resolved by :func:`resolve_root`. Raises ``ValueError`` for an unknown
    room or malformed data (message ``<file>:<line>: ...``), ``FileNotFoundError`` for a
    missing root or file.
    """
    if room not in ROOMS:
        raise ValueError(f"unknown Cornell room {room!r}; allowed rooms: {', '.join(ROOMS)}")
    root = resolve_root(root)
    raw_label_names = _read_raw_label_names(root / "labels.txt")
    room_dir = root / room
    raw_to_class = _read_label_map(room_dir / "labelmap.txt", len(raw_label_names))
    object_groups = _read_object_groups(room_dir / "objectmap.txt")
    table = _read_segment_table(room_dir / "data_nodefeats.txt", len(raw_label_names))
    svmstruct_dir = room_dir / "svmstruct" if room in _ROOMS_WITH_SVMSTRUCT else None
    scenes = [_make_scene(table, rows, raw_label_names, raw_to_class, svmstruct_dir)
              for rows in table.rows_by_scene()]
    numbers = [scene.scene for scene in scenes]
    folds, fold_scheme = ((_read_folds(svmstruct_dir, numbers), "original")
                          if svmstruct_dir is not None
                          else (_contiguous_folds(numbers), "contiguous"))
    class_raw_labels = tuple(tuple(np.flatnonzero(raw_to_class == k).tolist())
                             for k in range(NUM_CLASSES))
    return CornellDataset(
        room=room,
        root=root,
        feature_names=table.column_names[_ID_COLUMNS:],
        raw_label_names=raw_label_names,
        class_ids=_read_only(np.arange(1, NUM_CLASSES + 1, dtype=np.int64)),
        class_names=_class_names(class_raw_labels, raw_label_names, table.raw_label),
        class_raw_labels=class_raw_labels,
        object_groups=object_groups,
        scenes=scenes,
        folds=folds,
        fold_scheme=fold_scheme,
    )


def resolve_root(root: str | os.PathLike | None = None) -> Path:
    """The data folder: ``root`` if given, else ``$ILCRF_CORNELL_ROOT`` if set, else the
    first that exists of the per-user data folder (where ``ilcrf data add cornell PATH``
    puts a verified copy, :func:`~ilcrf_pyro.data.sources.user_data_dir`) and the default
    location beside the checkout (:func:`default_root`).

    Raises ``FileNotFoundError`` saying where it looked when there is no such folder.
    """
    from ilcrf_pyro.data.sources import cornell_candidates

    looked = [("the root argument", Path(root))] if root is not None else cornell_candidates()
    for _, candidate in looked:
        if candidate.is_dir():
            return candidate
    where = ", ".join(f"{path} (from {source})" for source, path in looked)
    raise FileNotFoundError(
        f"Cornell RGB-D data folder not found: {where}. Pass load_cornell(room, root=...), "
        f"set {ROOT_ENV_VAR} to the folder that holds labels.txt, home/ and office/, or "
        f"add a copy with 'ilcrf data add cornell PATH'."
    )


def default_root() -> Path:
    """``<repo>/../shared/data/cornell_rgbd``, where ``<repo>`` holds the package folder."""
    repo = Path(__file__).resolve().parents[2]
    return repo.parent / "shared" / "data" / "cornell_rgbd"


# ---------------------------------------------------------------------------------------
# Errors and generic parsing


def _line_error(path: Path, lineno: int, problem: str) -> ValueError:
    return ValueError(f"{path}:{lineno}: {problem}")


def _require_rows(ok: np.ndarray, path: Path, linenos: np.ndarray,
                  problem: Callable[[int], str]) -> None:
    """Raise at the first row ``i`` with ``ok[i]`` False; ``problem(i)`` describes it.

    ``ok`` and ``linenos`` are ``(R,)``: a per-row check and each row's line number.
    """
    bad = np.flatnonzero(~ok)
    if bad.size:
        row = int(bad[0])
        raise _line_error(path, int(linenos[row]), problem(row))


def _line_numbers(first: int, count: int) -> np.ndarray:
    return np.arange(first, first + count)


def _repeats(keys: np.ndarray) -> np.ndarray:
    """``(R,)`` bool: the row's key (``keys`` row, ``(R,)`` or ``(R, K)``) occurs earlier."""
    _, first = np.unique(keys, axis=0, return_index=True)
    repeated = np.ones(len(keys), dtype=bool)
    repeated[first] = False
    return repeated


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


def _read_lines(path: Path) -> list[str]:
    """The file's lines without terminators (LF or CRLF); trailing blank lines dropped."""
    if not path.is_file():
        raise FileNotFoundError(f"Cornell RGB-D file not found: {path}")
    # split("\n") rather than splitlines(): line numbers must match what an editor shows.
    lines = [line.rstrip("\r") for line in path.read_text(encoding="utf-8").split("\n")]
    while lines and not lines[-1].strip():
        lines.pop()
    return lines


def _parse_table(path: Path, lines: list[str], first_lineno: int, num_columns: int,
                 dtype: type[np.generic]) -> np.ndarray:
    """Whitespace-separated numbers, one row per line -> ``(len(lines), num_columns)``.

    ``lines[0]`` is line ``first_lineno`` of ``path``. One C-level ``np.loadtxt`` call
    does the work; only when it fails is the offending line searched for.
    """
    if not lines:
        return np.empty((0, num_columns), dtype=dtype)
    try:
        table = np.loadtxt(lines, dtype=dtype, comments=None, ndmin=2)
    except ValueError:
        pass
    else:
        # loadtxt silently skips blank lines and accepts any uniform column count.
        if table.shape == (len(lines), num_columns):
            return table
    raise _bad_line_error(path, lines, first_lineno, num_columns, dtype)


def _bad_line_error(path: Path, lines: list[str], first_lineno: int, num_columns: int,
                    dtype: type[np.generic]) -> ValueError:
    kind = "an integer" if np.issubdtype(dtype, np.integer) else "a number"
    for lineno, line in enumerate(lines, first_lineno):
        tokens = line.split()
        if len(tokens) != num_columns:
            return _line_error(path, lineno,
                               f"expected {num_columns} columns, found {len(tokens)}")
        if not _parses_as(line, dtype):
            bad = next((token for token in tokens if not _parses_as(token, dtype)), line)
            return _line_error(path, lineno, f"expected {kind}, found {bad!r}")
    # Not expected (loadtxt rejected the block but accepts every line of it); still an error.
    return ValueError(f"{path}: lines {first_lineno}..{first_lineno + len(lines) - 1} "
                      f"do not form a table of {num_columns} columns")


def _parses_as(text: str, dtype: type[np.generic]) -> bool:
    # The same parser as the fast path, so that both agree on what is a number.
    try:
        np.loadtxt([text], dtype=dtype, comments=None)
    except ValueError:
        return False
    return True


# ---------------------------------------------------------------------------------------
# Vocabulary files


def _read_raw_label_names(path: Path) -> tuple[str, ...]:
    """Raw label names; raw id ``r`` (1-based line number) is element ``r - 1``."""
    lines = _read_lines(path)
    for lineno, line in enumerate(lines, 1):
        if len(line.split()) != 1:
            raise _line_error(path, lineno, f"expected one raw label name, found {line!r}")
    return tuple(line.strip() for line in lines)


def _read_label_map(path: Path, num_raw_labels: int) -> np.ndarray:
    """``(num_raw_labels + 1,)`` int64: class index of each raw id (slot 0 unused), or -1."""
    lines = _read_lines(path)
    pairs = _parse_table(path, lines, 1, 2, np.int64)
    raw, class_id = pairs[:, 0], pairs[:, 1]
    linenos = _line_numbers(1, len(lines))
    _require_rows((raw >= 1) & (raw <= num_raw_labels), path, linenos,
                  lambda i: f"unknown raw label id {raw[i]} (labels.txt has 1..{num_raw_labels})")
    _require_rows((class_id >= 1) & (class_id <= NUM_CLASSES), path, linenos,
                  lambda i: f"class id {class_id[i]} outside 1..{NUM_CLASSES}")
    _require_rows(~_repeats(raw), path, linenos,
                  lambda i: f"raw label id {raw[i]} is mapped twice")
    unmapped = np.setdiff1d(np.arange(1, NUM_CLASSES + 1), class_id)
    if unmapped.size:
        raise ValueError(f"{path}: no raw label maps to class id(s) {unmapped.tolist()}")
    raw_to_class = np.full(num_raw_labels + 1, UNEVALUATED, dtype=np.int64)
    raw_to_class[raw] = class_id - 1
    return raw_to_class


def _read_object_groups(path: Path) -> list[tuple[int, ...]]:
    """Per line, the class indices (class id - 1) that are parts of one object."""
    groups: list[tuple[int, ...]] = []
    grouped: set[int] = set()
    for lineno, line in enumerate(_read_lines(path), 1):
        tokens = line.split()
        if not tokens or not all(_UNSIGNED_INT.fullmatch(token) for token in tokens):
            raise _line_error(path, lineno, f"expected class ids, found {line!r}")
        class_ids = [int(token) for token in tokens]
        for class_id in class_ids:
            if not 1 <= class_id <= NUM_CLASSES:
                raise _line_error(path, lineno, f"class id {class_id} outside 1..{NUM_CLASSES}")
            if class_id in grouped:
                raise _line_error(path, lineno, f"class id {class_id} is already in a group")
            grouped.add(class_id)
        groups.append(tuple(class_id - 1 for class_id in class_ids))
    return groups


def _class_names(class_raw_labels: tuple[tuple[int, ...], ...],
                 raw_label_names: tuple[str, ...], raw_labels: np.ndarray) -> tuple[str, ...]:
    """Per class, the name of its most frequent raw label in ``raw_labels`` (ties: lower id)."""
    counts = np.bincount(raw_labels, minlength=len(raw_label_names) + 1)
    # argmax returns the first maximum, and the raw ids are ascending.
    return tuple(raw_label_names[ids[int(np.argmax(counts[list(ids)]))] - 1]
                 for ids in class_raw_labels)


# ---------------------------------------------------------------------------------------
# data_nodefeats.txt


@dataclass(frozen=True)
class _SegmentTable:
    """The rows of a ``data_nodefeats.txt``, in file order; R rows."""

    column_names: tuple[str, ...]  # 55: the 3 id columns, then the features
    scene: np.ndarray  # (R,) int64
    segment: np.ndarray  # (R,) int64
    raw_label: np.ndarray  # (R,) int64
    features: np.ndarray  # (R, 52) float64

    def rows_by_scene(self) -> list[np.ndarray]:
        """Row indices of each scene, ascending scene number, each by ascending segment."""
        order = np.lexsort((self.segment, self.scene))
        starts = np.flatnonzero(np.diff(self.scene[order])) + 1
        return np.split(order, starts)


def _read_segment_table(path: Path, num_raw_labels: int) -> _SegmentTable:
    lines = _read_lines(path)
    column_names, data_index = _read_column_names(path, lines)
    first_lineno = data_index + 2
    table = _parse_table(path, lines[data_index + 1:], first_lineno, len(column_names),
                         np.float64)
    if not len(table):
        raise ValueError(f"{path}: no segment rows after '@DATA'")
    linenos = _line_numbers(first_lineno, len(table))
    finite = np.isfinite(table)
    _require_rows(finite.all(axis=1), path, linenos,
                  lambda i: _non_finite_problem(table[i], finite[i], column_names))
    ids = table[:, :_ID_COLUMNS]
    _require_rows(((ids == np.round(ids)) & (ids >= 0) & (ids < _MAX_ID)).all(axis=1),
                  path, linenos,
                  lambda i: f"scene, segment and label ids must be non-negative integers, "
                            f"found {ids[i].tolist()}")
    scene, segment, raw_label = ids.astype(np.int64).T
    _require_rows((raw_label >= 1) & (raw_label <= num_raw_labels), path, linenos,
                  lambda i: f"unknown raw label id {raw_label[i]} "
                            f"(labels.txt has 1..{num_raw_labels})")
    _require_rows(~_repeats(np.stack([scene, segment], axis=1)), path, linenos,
                  lambda i: f"segment {segment[i]} of scene {scene[i]} is listed twice")
    return _SegmentTable(column_names, scene, segment, raw_label, table[:, _ID_COLUMNS:])


def _read_column_names(path: Path, lines: list[str]) -> tuple[tuple[str, ...], int]:
    """The names of the ``#name`` lines and the index of the ``@DATA`` line."""
    data_index = next((i for i, line in enumerate(lines) if line.strip() == "@DATA"), None)
    if data_index is None:
        raise ValueError(f"{path}: no '@DATA' line")
    for lineno, line in enumerate(lines[:data_index], 1):
        if not line.startswith("#") or not line[1:].strip():
            raise _line_error(path, lineno, f"expected a '#name' header line, found {line!r}")
    names = tuple(line[1:].strip() for line in lines[:data_index])
    expected = _ID_COLUMNS + NUM_NODE_FEATURES
    if len(names) != expected:
        raise _line_error(path, data_index + 1,
                          f"{len(names)} '#name' lines precede @DATA, expected {expected}")
    return names, data_index


def _non_finite_problem(row: np.ndarray, finite: np.ndarray,
                        column_names: tuple[str, ...]) -> str:
    column = int(np.flatnonzero(~finite)[0])
    return f"non-finite value {row[column]} in column {column + 1} ({column_names[column]})"


# ---------------------------------------------------------------------------------------
# Scenes and svm-struct graphs


def _make_scene(table: _SegmentTable, rows: np.ndarray, raw_label_names: tuple[str, ...],
                raw_to_class: np.ndarray, svmstruct_dir: Path | None) -> CornellScene:
    """The scene made of ``table`` rows ``rows``, with its graph if ``svmstruct_dir``."""
    number = int(table.scene[rows[0]])
    segment_ids = table.segment[rows]
    raw_labels = table.raw_label[rows]
    labels = raw_to_class[raw_labels]
    graph = (_NO_GRAPH if svmstruct_dir is None else
             _read_svmstruct(svmstruct_dir / f"datas_{number}.txt", segment_ids, labels))
    return CornellScene(
        scene=number,
        segment_ids=_read_only(segment_ids),
        node_features=_read_only(table.features[rows]),
        raw_labels=_read_only(raw_labels),
        raw_label_names=tuple(raw_label_names[r - 1] for r in raw_labels),
        labels=_read_only(labels),
        binned_node_features=graph.binned_node_features,
        edges=graph.edges,
        edge_features=graph.edge_features,
        num_assoc=graph.num_assoc,
    )


@dataclass(frozen=True)
class _Graph:
    """The svm-struct fields of a :class:`CornellScene` (shapes there)."""

    binned_node_features: np.ndarray | None
    edges: np.ndarray | None
    edge_features: np.ndarray | None
    num_assoc: int | None


_NO_GRAPH = _Graph(None, None, None, None)


def _read_svmstruct(path: Path, segment_ids: np.ndarray, labels: np.ndarray) -> _Graph:
    """The graph of one svm-struct scene file, aligned to the scene's segments.

    ``segment_ids`` / ``labels``: ``(S,)`` of the scene (ascending ids, class indices).
    """
    lines = _read_lines(path)
    num_nodes, num_assoc = _read_svmstruct_header(path, lines)
    node_head, node_values = _parse_svm_block(path, lines[1:1 + num_nodes], 2, _NODE_HEAD,
                                              NUM_BINNED_NODE_FEATURES)
    node_rows = _match_nodes(path, node_head, segment_ids, labels)
    edge_first_lineno = 2 + num_nodes
    edge_head, edge_values = _parse_svm_block(path, lines[1 + num_nodes:], edge_first_lineno,
                                              _EDGE_HEAD, NUM_EDGE_FEATURES)
    is_node = np.zeros(len(segment_ids), dtype=bool)
    is_node[node_rows] = True
    edges = _match_edges(path, edge_head, edge_first_lineno, segment_ids, labels, is_node)
    binned = np.full((len(segment_ids), NUM_BINNED_NODE_FEATURES), np.nan)
    binned[node_rows] = node_values
    return _Graph(_read_only(binned), _read_only(edges), _read_only(edge_values), num_assoc)


def _read_svmstruct_header(path: Path, lines: list[str]) -> tuple[int, int]:
    """(N, NUM_ASSOC) from the ``N E K NUM_ASSOC`` line, checked against the line count."""
    fields = lines[0].split() if lines else []
    if len(fields) != 4 or not all(_UNSIGNED_INT.fullmatch(field) for field in fields):
        raise _line_error(path, 1, "expected the header 'N E K NUM_ASSOC' (4 non-negative "
                                   f"integers), found {lines[0] if lines else ''!r}")
    num_nodes, num_edges, num_classes, num_assoc = map(int, fields)
    if num_classes != NUM_CLASSES:
        raise _line_error(path, 1, f"header K = {num_classes}, expected {NUM_CLASSES} classes")
    if num_assoc > NUM_EDGE_FEATURES:
        raise _line_error(path, 1, f"header NUM_ASSOC = {num_assoc} exceeds the "
                                   f"{NUM_EDGE_FEATURES} edge features")
    if len(lines) - 1 != num_nodes + num_edges:
        raise _line_error(path, 1, f"header announces {num_nodes} node and {num_edges} edge "
                                   f"lines, but {len(lines) - 1} lines follow")
    return num_nodes, num_assoc


def _parse_svm_block(path: Path, lines: list[str], first_lineno: int, num_head: int,
                     num_features: int) -> tuple[np.ndarray, np.ndarray]:
    """Lines ``h_1 .. h_num_head 1:v_1 .. D:v_D`` (dense, 0/1 values).

    Returns ``(n, num_head)`` int64 head fields and ``(n, D)`` float64 values.
    """
    linenos = _line_numbers(first_lineno, len(lines))
    colons = np.array([line.count(":") for line in lines], dtype=np.int64)
    _require_rows(colons == num_features, path, linenos,
                  lambda i: f"expected {num_features} index:value pairs, "
                            f"found {colons[i]} ':'")
    # All fields are integers, and integer parsing is several times faster than float.
    table = _parse_table(path, [line.replace(":", " ") for line in lines], first_lineno,
                         num_head + 2 * num_features, np.int64)
    indices, values = table[:, num_head::2], table[:, num_head + 1::2]
    _require_rows((indices == np.arange(1, num_features + 1)).all(axis=1), path, linenos,
                  lambda i: f"feature indices must run 1..{num_features} in order")
    _require_rows(((values == 0) | (values == 1)).all(axis=1), path, linenos,
                  lambda i: "binned feature values must be 0 or 1")
    return table[:, :num_head], values.astype(np.float64)


def _segment_rows(segment_ids: np.ndarray, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``queries`` in ascending ``segment_ids`` (S >= 1), and whether found."""
    rows = np.minimum(np.searchsorted(segment_ids, queries), len(segment_ids) - 1)
    return rows, segment_ids[rows] == queries


def _match_nodes(path: Path, head: np.ndarray, segment_ids: np.ndarray,
                 labels: np.ndarray) -> np.ndarray:
    """``(N,)`` scene rows of the node lines, checked against ``data_nodefeats``."""
    linenos = _line_numbers(2, len(head))
    class_id, segment = head[:, 0], head[:, 1]
    rows, found = _segment_rows(segment_ids, segment)
    _require_rows(found, path, linenos,
                  lambda i: f"segment {segment[i]} is not in data_nodefeats.txt for this scene")
    _require_rows(~_repeats(segment), path, linenos,
                  lambda i: f"segment {segment[i]} has a second node line")
    _require_rows(class_id - 1 == labels[rows], path, linenos,
                  lambda i: f"class {class_id[i]} disagrees with labelmap.txt, which gives "
                            f"segment {segment[i]} {_class_phrase(labels[rows[i]])}")
    unlisted = np.setdiff1d(np.flatnonzero(labels != UNEVALUATED), rows)
    if unlisted.size:
        raise _line_error(path, 1, f"evaluated segments {segment_ids[unlisted].tolist()} "
                                   "have no node line")
    return rows


def _edge_end_rows(path: Path, linenos: np.ndarray, class_id: np.ndarray, segment: np.ndarray,
                   segment_ids: np.ndarray, labels: np.ndarray, is_node: np.ndarray) -> np.ndarray:
    """``(E,)`` scene rows of one end (``class_id``, ``segment`` columns) of the edges."""
    rows, found = _segment_rows(segment_ids, segment)
    _require_rows(found & is_node[rows], path, linenos,
                  lambda i: f"edge refers to segment {segment[i]}, which has no node line")
    _require_rows(class_id - 1 == labels[rows], path, linenos,
                  lambda i: f"edge class {class_id[i]} disagrees with the node line of "
                            f"segment {segment[i]}")
    return rows


def _class_phrase(label: int) -> str:
    return "no evaluated class" if label == UNEVALUATED else f"class {label + 1}"


def _match_edges(path: Path, head: np.ndarray, first_lineno: int, segment_ids: np.ndarray,
                 labels: np.ndarray, is_node: np.ndarray) -> np.ndarray:
    """``(E, 2)`` int64 scene rows of the edge lines' (seg1, seg2), checked against the nodes."""
    linenos = _line_numbers(first_lineno, len(head))
    edges = np.stack([_edge_end_rows(path, linenos, head[:, end], head[:, 2 + end],
                                     segment_ids, labels, is_node) for end in (0, 1)],
                     axis=1)
    _require_rows(edges[:, 0] != edges[:, 1], path, linenos,
                  lambda i: f"edge joins segment {head[i, 2]} to itself")
    _require_rows(~_repeats(edges), path, linenos,
                  lambda i: f"edge {head[i, 2]} -> {head[i, 3]} is listed twice")
    return edges


# ---------------------------------------------------------------------------------------
# Folds


def _read_folds(svmstruct_dir: Path, scene_numbers: list[int]) -> list[list[int]]:
    """The scene numbers of ``fold1.test`` .. ``fold4.test``; they must partition the scenes."""
    known = set(scene_numbers)
    fold_of: dict[int, str] = {}
    folds = []
    for k in range(1, NUM_FOLDS + 1):
        path = svmstruct_dir / f"fold{k}.test"
        fold = []
        for lineno, line in enumerate(_read_lines(path), 1):
            match = _FOLD_ENTRY.fullmatch(line.strip())
            if match is None:
                raise _line_error(path, lineno, f"expected 'datas_<scene>.txt', found {line!r}")
            number = int(match[1])
            if number not in known:
                raise _line_error(path, lineno, f"scene {number} is not in data_nodefeats.txt")
            if number in fold_of:
                raise _line_error(path, lineno, f"scene {number} is already in {fold_of[number]}")
            fold_of[number] = path.name
            fold.append(number)
        folds.append(fold)
    unassigned = sorted(known - fold_of.keys())
    if unassigned:
        raise ValueError(f"{svmstruct_dir}: scenes {unassigned} are in no fold*.test file")
    return folds


def _contiguous_folds(scene_numbers: list[int]) -> list[list[int]]:
    """Ascending scene numbers cut into 4 contiguous blocks of near-equal size."""
    return [block.tolist() for block in np.array_split(np.sort(scene_numbers), NUM_FOLDS)]
