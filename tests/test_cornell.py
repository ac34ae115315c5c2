"""Tests of the Cornell RGB-D loader.

Two sources: a tiny dataset written to ``tmp_path`` in the real format (always runs;
most malformed-input cases corrupt one of its lines), and the real data at the default
root (skipped where it is absent), checked against its published counts and against
independent, naive re-parses of its files.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from _cornell_data import real_root

import ilcrf_pyro.data.cornell as cornell
from ilcrf_pyro.data.cornell import (
    NUM_BINNED_NODE_FEATURES,
    NUM_CLASSES,
    NUM_EDGE_FEATURES,
    NUM_NODE_FEATURES,
    ROOT_ENV_VAR,
    UNEVALUATED,
    CornellDataset,
    load_cornell,
    resolve_root,
)

# ---------------------------------------------------------------------------------------
# The tiny dataset: 4 scenes of 3 segments per room. Raw labels 1..17 map to classes
# 1..17 and raw 18 to class 1 as well; raw 19 is unmapped. Segment 1 of scene s has raw
# label s, segment 2 raw 18, segment 3 raw 19 (unevaluated).

TINY_SCENES = (1, 2, 3, 4)
TINY_NUM_RAW = 19
# data_nodefeats.txt: 55 '#name' lines, '@DATA' on line 56, then rows in this order.
TINY_ROW_ORDER = [(2, 1), (2, 2), (2, 3), (1, 1), (1, 2), (1, 3), (3, 1), (3, 2), (3, 3),
                  (4, 1), (4, 2), (4, 3)]
TINY_FIRST_ROW_LINE = 57
# datas_<s>.txt: header on line 1, node lines 2 (segment 2) and 3 (segment 1), edge lines
# 4 (1 -> 2) and 5 (2 -> 1).


def _tiny_raw_label(scene: int, segment: int) -> int:
    return {1: scene, 2: 18, 3: 19}[segment]


def _tiny_features(scene: int, segment: int) -> np.ndarray:
    return np.random.default_rng(100 * scene + segment).uniform(-1.0, 1.0, NUM_NODE_FEATURES)


def _tiny_bits(seed: int, count: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 2, count)


def _svm_pairs(values: np.ndarray) -> str:
    return " ".join(f"{i}:{v}" for i, v in enumerate(values, 1))


def _write_tiny_room(room_dir: Path, with_svmstruct: bool) -> None:
    room_dir.mkdir(parents=True)
    labelmap = [f"{r} {r}" for r in range(1, NUM_CLASSES + 1)] + ["18 1"]
    (room_dir / "labelmap.txt").write_text("\n".join(labelmap) + "\n")
    groups = ["1", "2\t3"] + [str(c) for c in range(4, NUM_CLASSES + 1)]
    (room_dir / "objectmap.txt").write_text("\n".join(groups) + "\n")
    header = ["#Scene_number", "#Segment_number", "#Segment_label"]
    header += [f"#f{j}" for j in range(NUM_NODE_FEATURES)]
    rows = ["\t".join([str(s), str(g), str(_tiny_raw_label(s, g))]
                      + [repr(float(v)) for v in _tiny_features(s, g)]) + "\t"
            for s, g in TINY_ROW_ORDER]
    (room_dir / "data_nodefeats.txt").write_text("\n".join([*header, "@DATA", *rows]) + "\n")
    if with_svmstruct:
        _write_tiny_svmstruct(room_dir / "svmstruct")


def _write_tiny_svmstruct(svm_dir: Path) -> None:
    svm_dir.mkdir()
    for s in TINY_SCENES:
        nodes = [f"1 2 {_svm_pairs(_tiny_bits(10 * s + 2, NUM_BINNED_NODE_FEATURES))}",
                 f"{s} 1 {_svm_pairs(_tiny_bits(10 * s + 1, NUM_BINNED_NODE_FEATURES))}"]
        edges = [f"{s} 1 1 2 {_svm_pairs(_tiny_bits(10 * s + 3, NUM_EDGE_FEATURES))}",
                 f"1 {s} 2 1 {_svm_pairs(_tiny_bits(10 * s + 4, NUM_EDGE_FEATURES))}"]
        (svm_dir / f"datas_{s}.txt").write_text("\n".join(["2 2 17 10", *nodes, *edges]) + "\n")
        (svm_dir / f"fold{s}.test").write_text(f"datas_{s}.txt\r\n")


@pytest.fixture
def tiny_root(tmp_path: Path) -> Path:
    root = tmp_path / "tiny"
    root.mkdir()
    (root / "labels.txt").write_text("\n".join(f"label{r}" for r in range(1, 20)) + "\n")
    _write_tiny_room(root / "home", with_svmstruct=True)
    _write_tiny_room(root / "office", with_svmstruct=False)
    return root


def _edit_line(path: Path, lineno: int, edit: Callable[[str], str]) -> None:
    """Replace 1-based line ``lineno`` of ``path`` by ``edit(line)`` (a real file afterwards)."""
    lines = path.read_text().split("\n")
    lines[lineno - 1] = edit(lines[lineno - 1])
    text = "\n".join(lines)
    path.unlink()  # it may be a symlink into the read-only real data
    path.write_text(text)


def _set_field(index: int, value: str) -> Callable[[str], str]:
    """An edit that sets whitespace-separated field ``index`` of a line (tabs kept as spaces)."""
    def edit(line: str) -> str:
        fields = line.split()
        fields[index] = value
        return " ".join(fields)
    return edit


def _assert_names_line(error: pytest.ExceptionInfo, path: Path, lineno: int) -> None:
    message = str(error.value)
    assert f"{path}:{lineno}:" in message
    assert f"{path.name}:{lineno}" in message


# ---------------------------------------------------------------------------------------
# The tiny dataset: structure and alignment


def test_tiny_home_loads_sorted_and_aligned(tiny_root: Path) -> None:
    ds = load_cornell("home", root=tiny_root)
    assert [s.scene for s in ds] == list(TINY_SCENES)
    assert ds.num_segments == 12 and ds.num_evaluated == 8
    assert ds.feature_names == tuple(f"f{j}" for j in range(NUM_NODE_FEATURES))
    for scene in ds:
        s = scene.scene
        np.testing.assert_array_equal(scene.segment_ids, [1, 2, 3])
        np.testing.assert_array_equal(scene.raw_labels, [s, 18, 19])
        assert scene.raw_label_names == (f"label{s}", "label18", "label19")
        np.testing.assert_array_equal(scene.labels, [s - 1, 0, UNEVALUATED])
        np.testing.assert_array_equal(scene.evaluated, [True, True, False])
        for row, segment in enumerate((1, 2)):
            np.testing.assert_array_equal(scene.node_features[row], _tiny_features(s, segment))
            np.testing.assert_array_equal(scene.binned_node_features[row],
                                          _tiny_bits(10 * s + segment, 520))
        assert np.isnan(scene.binned_node_features[2]).all()
        np.testing.assert_array_equal(scene.edges, [[0, 1], [1, 0]])
        np.testing.assert_array_equal(scene.edge_features[0], _tiny_bits(10 * s + 3, 430))
        np.testing.assert_array_equal(scene.edge_features[1], _tiny_bits(10 * s + 4, 430))
        assert scene.num_assoc == 10


def test_tiny_vocabulary_and_class_names(tiny_root: Path) -> None:
    ds = load_cornell("home", root=tiny_root)
    np.testing.assert_array_equal(ds.class_ids, np.arange(1, 18))
    assert ds.raw_label_names == tuple(f"label{r}" for r in range(1, 20))
    assert ds.class_raw_labels[0] == (1, 18)
    assert ds.class_raw_labels[1:] == tuple((r,) for r in range(2, 18))
    # Raw 18 labels 4 segments, raw 1 one segment: class 1 is named after raw 18.
    assert ds.class_names[0] == "label18"
    assert ds.class_names[1:] == tuple(f"label{r}" for r in range(2, 18))
    assert ds.object_groups == [(0,), (1, 2), *[(c,) for c in range(3, 17)]]
    assert ds.same_object[1, 2] and ds.same_object[2, 1] and not ds.same_object[0, 1]
    np.testing.assert_array_equal(np.diag(ds.same_object), True)


def test_tiny_office_has_no_graph_and_contiguous_folds(tiny_root: Path) -> None:
    ds = load_cornell("office", root=tiny_root)
    assert all(s.binned_node_features is None and s.edges is None and s.edge_features is None
               and s.num_assoc is None for s in ds)
    assert ds.folds == [[1], [2], [3], [4]] and ds.fold_scheme == "contiguous"
    assert load_cornell("home", root=tiny_root).fold_scheme == "original"


@pytest.mark.parametrize("seed", [-1, 1.5, True, "0"])
def test_shuffled_rejects_bad_seed(tiny_root: Path, seed: object) -> None:
    with pytest.raises(ValueError, match=r"CornellDataset.shuffled \(office\): seed must be "
                                         r"an integer >= 0"):
        load_cornell("office", root=tiny_root).shuffled(seed)


def test_arrays_are_read_only(tiny_root: Path) -> None:
    scene = load_cornell("home", root=tiny_root).scenes[0]
    for array in (scene.segment_ids, scene.node_features, scene.raw_labels, scene.labels,
                  scene.binned_node_features, scene.edges, scene.edge_features):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 0


# ---------------------------------------------------------------------------------------
# Malformed input: ValueError naming the file and the 1-based line

ROW = TINY_FIRST_ROW_LINE + 1  # scene 2, segment 2 (raw 18)

MALFORMED_LINES = {
    # data_nodefeats.txt
    "too few columns": ("home/data_nodefeats.txt", ROW, lambda line: line.rsplit("\t", 2)[0],
                        "expected 55 columns, found 54"),
    "non-numeric value": ("home/data_nodefeats.txt", ROW, _set_field(10, "abc"),
                          "expected a number, found 'abc'"),
    "NaN feature": ("home/data_nodefeats.txt", ROW, _set_field(10, "nan"),
                    "non-finite value nan in column 11 (f7)"),
    "inf feature": ("office/data_nodefeats.txt", ROW, _set_field(3, "-inf"),
                    "non-finite value -inf in column 4 (f0)"),
    "unknown raw label id": ("home/data_nodefeats.txt", ROW, _set_field(2, "99"),
                             "unknown raw label id 99"),
    "fractional segment id": ("home/data_nodefeats.txt", ROW, _set_field(1, "1.5"),
                              "must be non-negative integers"),
    "duplicate segment": ("home/data_nodefeats.txt", ROW, _set_field(1, "1"),
                          "segment 1 of scene 2 is listed twice"),
    "header line without #": ("home/data_nodefeats.txt", 4, lambda line: line[1:],
                              "expected a '#name' header line"),
    # vocabulary files
    "labels.txt blank line": ("labels.txt", 5, lambda line: "", "expected one raw label name"),
    "labelmap unknown raw id": ("home/labelmap.txt", 3, _set_field(0, "77"),
                                "unknown raw label id 77"),
    "labelmap one column": ("office/labelmap.txt", 3, lambda line: "3",
                            "expected 2 columns, found 1"),
    "labelmap class out of range": ("home/labelmap.txt", 2, _set_field(1, "18"),
                                    "class id 18 outside 1..17"),
    "objectmap class out of range": ("home/objectmap.txt", 2, lambda line: "2\t30",
                                     "class id 30 outside 1..17"),
    "objectmap class in two groups": ("home/objectmap.txt", 3, lambda line: "4\t2",
                                      "class id 2 is already in a group"),
    # svm-struct scene files
    "header node count": ("home/svmstruct/datas_3.txt", 1, lambda line: "3 2 17 10",
                          "header announces 3 node and 2 edge lines, but 4 lines follow"),
    "header K": ("home/svmstruct/datas_3.txt", 1, lambda line: "2 2 16 10", "header K = 16"),
    "header not integers": ("home/svmstruct/datas_3.txt", 1, lambda line: "2 2 17",
                            "expected the header 'N E K NUM_ASSOC'"),
    "node segment not in data_nodefeats": ("home/svmstruct/datas_3.txt", 3, _set_field(1, "7"),
                                           "segment 7 is not in data_nodefeats.txt"),
    "node label disagrees with labelmap": ("home/svmstruct/datas_3.txt", 2, _set_field(0, "5"),
                                           "class 5 disagrees with labelmap.txt"),
    "node of unevaluated segment": ("home/svmstruct/datas_3.txt", 2, _set_field(1, "3"),
                                    "gives segment 3 no evaluated class"),
    "node value not binary": ("home/svmstruct/datas_3.txt", 3, _set_field(9, "8:2"),
                              "binned feature values must be 0 or 1"),
    "node value not an integer": ("home/svmstruct/datas_3.txt", 3, _set_field(9, "8:x"),
                                  "expected an integer, found 'x'"),
    "node feature index out of order": ("home/svmstruct/datas_3.txt", 3, _set_field(9, "9:1"),
                                        "feature indices must run 1..520"),
    "node pair without colon": ("home/svmstruct/datas_3.txt", 3, _set_field(9, "8 1"),
                                "expected 520 index:value pairs, found 519"),
    "edge to unknown segment": ("home/svmstruct/datas_3.txt", 4, _set_field(3, "9"),
                                "edge refers to segment 9, which has no node line"),
    "edge to unevaluated segment": ("home/svmstruct/datas_3.txt", 5, _set_field(2, "3"),
                                    "edge refers to segment 3, which has no node line"),
    "edge class disagrees": ("home/svmstruct/datas_3.txt", 5, _set_field(1, "4"),
                             "edge class 4 disagrees with the node line of segment 1"),
    "edge too short": ("home/svmstruct/datas_3.txt", 5, lambda line: line.rsplit(" ", 1)[0],
                       "expected 430 index:value pairs, found 429"),
    "edge self loop": ("home/svmstruct/datas_3.txt", 4, lambda line: "3 3 1 1" + line[7:],
                       "edge joins segment 1 to itself"),
    "edge twice": ("home/svmstruct/datas_3.txt", 5, lambda line: "3 1 1 2" + line[7:],
                   "edge 1 -> 2 is listed twice"),
    # fold files
    "fold names unknown scene": ("home/svmstruct/fold2.test", 1, lambda line: "datas_9.txt",
                                 "scene 9 is not in data_nodefeats.txt"),
    "fold repeats scene": ("home/svmstruct/fold2.test", 1, lambda line: "datas_1.txt",
                           "scene 1 is already in fold1.test"),
    "fold entry malformed": ("home/svmstruct/fold4.test", 1, lambda line: "scene4",
                             "expected 'datas_<scene>.txt'"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED_LINES))
def test_malformed_line_names_file_and_line(tiny_root: Path, case: str) -> None:
    relative, lineno, edit, fragment = MALFORMED_LINES[case]
    path = tiny_root / relative
    _edit_line(path, lineno, edit)
    with pytest.raises(ValueError, match=re.escape(fragment)) as error:
        load_cornell(relative.split("/")[0] if "/" in relative else "home", root=tiny_root)
    _assert_names_line(error, path, lineno)


def _drop_line(path: Path, lineno: int) -> None:
    lines = path.read_text().split("\n")
    del lines[lineno - 1]
    path.write_text("\n".join(lines))


def test_blank_node_lines(tiny_root: Path) -> None:
    path = tiny_root / "home/svmstruct/datas_1.txt"
    for lineno in (2, 3):
        _edit_line(path, lineno, lambda line: "  ")
    with pytest.raises(ValueError, match="expected 520 index:value pairs, found 0") as error:
        load_cornell("home", root=tiny_root)
    _assert_names_line(error, path, 2)


def test_header_count_matching_but_node_missing(tiny_root: Path) -> None:
    # Dropping node line 3 (segment 1) and announcing 1 node leaves an evaluated segment out.
    path = tiny_root / "home/svmstruct/datas_2.txt"
    _drop_line(path, 3)
    _edit_line(path, 1, lambda line: "1 2 17 10")
    with pytest.raises(ValueError, match=r"evaluated segments \[1\] have no node line") as error:
        load_cornell("home", root=tiny_root)
    _assert_names_line(error, path, 1)


def test_class_without_raw_label(tiny_root: Path) -> None:
    labelmap = tiny_root / "home/labelmap.txt"
    labelmap.write_text("\n".join(f"{r} {min(r, 16)}" for r in range(1, 18)) + "\n")
    with pytest.raises(ValueError, match=re.escape(f"{labelmap}: no raw label maps to class "
                                                   "id(s) [17]")):
        load_cornell("home", root=tiny_root)


def test_missing_data_marker(tiny_root: Path) -> None:
    nodefeats = tiny_root / "office/data_nodefeats.txt"
    _edit_line(nodefeats, 56, lambda line: "DATA")
    with pytest.raises(ValueError, match=re.escape(f"{nodefeats}: no '@DATA' line")):
        load_cornell("office", root=tiny_root)


def test_scene_in_no_fold(tiny_root: Path) -> None:
    (tiny_root / "home/svmstruct/fold4.test").write_text("")
    with pytest.raises(ValueError, match=r"svmstruct: scenes \[4\] are in no fold\*\.test"):
        load_cornell("home", root=tiny_root)


@pytest.mark.parametrize("relative", ["labels.txt", "home/labelmap.txt", "home/objectmap.txt",
                                      "home/data_nodefeats.txt", "home/svmstruct/datas_4.txt",
                                      "home/svmstruct/fold3.test", "office/data_nodefeats.txt"])
def test_missing_file_is_named(tiny_root: Path, relative: str) -> None:
    path = tiny_root / relative
    path.unlink()
    with pytest.raises(FileNotFoundError, match=re.escape(str(path))):
        load_cornell(relative.split("/")[0] if "/" in relative else "home", root=tiny_root)


# ---------------------------------------------------------------------------------------
# Arguments and root resolution


@pytest.mark.parametrize("room", ["kitchen", "Home", ""])
def test_unknown_room(room: str) -> None:
    with pytest.raises(ValueError, match="allowed rooms: home, office"):
        load_cornell(room)


@pytest.mark.parametrize("fold", [-1, 4, 1.0, "1"])
def test_split_rejects_bad_fold(tiny_root: Path, fold: object) -> None:
    with pytest.raises(ValueError, match=r"fold must be an integer in 0\.\.3"):
        load_cornell("office", root=tiny_root).split(fold)


def test_root_argument_and_env_var(tiny_root: Path, tmp_path: Path,
                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ROOT_ENV_VAR, str(tiny_root))
    from_env = load_cornell("home")
    assert from_env.root == tiny_root and from_env.num_segments == 12
    assert load_cornell("office", root=str(tiny_root)).root == tiny_root
    # The argument wins over the environment variable.
    monkeypatch.setenv(ROOT_ENV_VAR, str(tmp_path / "elsewhere"))
    assert load_cornell("home", root=tiny_root).root == tiny_root


def test_missing_root_argument(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere"
    with pytest.raises(FileNotFoundError) as error:
        load_cornell("home", root=missing)
    message = str(error.value)
    assert str(missing) in message and "root argument" in message
    assert "root=" in message and ROOT_ENV_VAR in message


def test_missing_env_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ROOT_ENV_VAR, str(tmp_path / "nowhere"))
    with pytest.raises(FileNotFoundError, match=re.escape(f"nowhere (from ${ROOT_ENV_VAR})")):
        load_cornell("office")


def test_missing_default_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ROOT_ENV_VAR, raising=False)
    monkeypatch.setattr(cornell, "default_root", lambda: tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError) as error:
        resolve_root()
    message = str(error.value)
    assert "nowhere (from the default location)" in message
    assert "root=" in message and ROOT_ENV_VAR in message


def test_default_root_is_beside_the_repo() -> None:
    repo = Path(cornell.__file__).resolve().parent.parent.parent
    assert cornell.default_root() == repo.parent / "shared" / "data" / "cornell_rgbd"


# ---------------------------------------------------------------------------------------
# The real data

COUNTS = {  # scenes, segments, in the 17 classes, majority class count (README table)
    "home": (28, 1387, 800, 235),
    "office": (24, 1108, 690, 181),
}
CLASS_NAMES = {
    "home": ("wall", "floor", "tableTop", "bed", "shelfRack", "bedSide", "pillow",
             "sofaBackRest", "sofaBase", "chairBackRest", "chairBase", "quilt", "sofaArm",
             "book", "laptopScreen", "tableLeg", "tableDrawer"),
    "office": ("wall", "tableTop", "floor", "monitor", "chairBackRest", "chairBase",
               "tableLeg", "keyboard", "tableDrawer", "cpuFront", "chairBack", "cpuSide",
               "cpuTop", "paper", "printerSide", "printerFront", "book"),
}


@pytest.fixture(scope="module")
def real() -> dict[str, CornellDataset]:
    root = real_root()
    return {room: load_cornell(room, root=root) for room in COUNTS}


@pytest.mark.parametrize("room", sorted(COUNTS))
def test_real_counts(real: dict[str, CornellDataset], room: str) -> None:
    ds = real[room]
    scenes, segments, evaluated, majority = COUNTS[room]
    assert (len(ds), ds.num_segments, ds.num_evaluated) == (scenes, segments, evaluated)
    assert ds.class_counts.sum() == evaluated and ds.class_counts.max() == majority
    assert sum(1 for _ in ds) == scenes


@pytest.mark.parametrize("room", sorted(COUNTS))
def test_real_vocabulary(real: dict[str, CornellDataset], room: str) -> None:
    ds = real[room]
    assert ds.class_names == CLASS_NAMES[room]
    assert len(ds.raw_label_names) == 129 and ds.raw_label_names[0] == "wall"
    assert [ds.raw_label_names[r - 1] for r in ds.class_raw_labels[0]] == ["wall", "window"]
    assert len(ds.feature_names) == NUM_NODE_FEATURES
    assert ds.feature_names[:3] == ("H_hist0", "H_hist1", "H_hist2")
    suffix = "0" if room == "home" else ""  # the rooms' '#name' headers differ so
    assert ds.feature_names[-1] == f"distance_from_wall{suffix}"
    grouped = sorted(c for group in ds.object_groups for c in group)
    assert grouped == list(range(NUM_CLASSES))  # objectmap.txt partitions the classes


@pytest.mark.parametrize("room", sorted(COUNTS))
def test_real_scene_arrays(real: dict[str, CornellDataset], room: str) -> None:
    ds = real[room]
    numbers = [s.scene for s in ds]
    assert numbers == sorted(numbers) and len(set(numbers)) == len(numbers)
    raw_to_class = {r: k for k, raws in enumerate(ds.class_raw_labels) for r in raws}
    for scene in ds:
        n = scene.num_segments
        assert np.all(np.diff(scene.segment_ids) > 0)
        assert scene.node_features.shape == (n, NUM_NODE_FEATURES)
        assert scene.node_features.dtype == np.float64
        assert np.isfinite(scene.node_features).all()
        assert scene.raw_labels.shape == scene.labels.shape == (n,)
        assert scene.raw_label_names == tuple(ds.raw_label_names[r - 1]
                                              for r in scene.raw_labels)
        expected = [raw_to_class.get(int(r), UNEVALUATED) for r in scene.raw_labels]
        np.testing.assert_array_equal(scene.labels, expected)
        np.testing.assert_array_equal(scene.evaluated, scene.labels >= 0)


@pytest.mark.parametrize("room", sorted(COUNTS))
def test_real_folds_partition_scenes(real: dict[str, CornellDataset], room: str) -> None:
    ds = real[room]
    assert len(ds.folds) == 4
    flat = [n for fold in ds.folds for n in fold]
    assert sorted(flat) == [s.scene for s in ds] and len(set(flat)) == len(flat)
    for k in range(4):
        train, test = ds.split(k)
        assert [s.scene for s in test] == sorted(ds.folds[k])
        assert sorted(s.scene for s in train + test) == [s.scene for s in ds]
        assert not {s.scene for s in train} & {s.scene for s in test}


def test_real_home_folds_are_the_original_files(real: dict[str, CornellDataset]) -> None:
    for k, fold in enumerate(real["home"].folds, 1):
        text = (real_root() / f"home/svmstruct/fold{k}.test").read_text()
        assert fold == [int(re.fullmatch(r"datas_(\d+)\.txt", line)[1])
                        for line in text.split()]
    assert [len(fold) for fold in real["home"].folds] == [7, 7, 7, 7]


def test_real_office_folds_are_contiguous_blocks(real: dict[str, CornellDataset]) -> None:
    assert real["office"].folds == [[1, 2, 3, 4, 5, 6], [7, 8, 9, 10, 11, 12],
                                    [13, 14, 15, 16, 17, 18], [19, 20, 21, 22, 24, 25]]
    assert all(s.edges is None and s.binned_node_features is None for s in real["office"])


@pytest.mark.parametrize("room", sorted(COUNTS))
def test_real_shuffled_splits_partition_scenes_by_seed(real: dict[str, CornellDataset],
                                                       room: str) -> None:
    ds = real[room]
    numbers = [s.scene for s in ds]
    splits = {seed: ds.shuffled(seed) for seed in range(6)}
    for seed, split in splits.items():
        assert split.fold_scheme == f"shuffled:{seed}" and split.scenes is ds.scenes
        flat = [n for fold in split.folds for n in fold]
        assert sorted(flat) == numbers and len(set(flat)) == len(flat)
        assert all(fold == sorted(fold) for fold in split.folds)
        assert {len(fold) for fold in split.folds} == {len(numbers) // 4}  # 24 and 28 scenes
        assert split.folds == ds.shuffled(seed).folds  # same seed, same folds
        train, test = split.split(2)
        assert [s.scene for s in test] == split.folds[2] and len(train) == len(numbers) - 6 \
            - (room == "home")
    assert len({str(split.folds) for split in splits.values()}) == 6
    assert all(split.folds != ds.folds for split in splits.values())
    assert ds.fold_scheme == {"home": "original", "office": "contiguous"}[room]  # untouched


def _naive_svmstruct(path: Path) -> tuple[list[tuple[int, int, list[int]]],
                                          list[tuple[int, int, int, int, list[int]]]]:
    """(nodes, edges) of one file, parsed the obvious way, in file order."""
    lines = path.read_text().splitlines()
    num_nodes, num_edges = map(int, lines[0].split()[:2])

    def values(pairs: list[str]) -> list[int]:
        return [int(pair.split(":")[1]) for pair in pairs]

    nodes = [(int(t[0]), int(t[1]), values(t[2:]))
             for t in map(str.split, lines[1:1 + num_nodes])]
    edges = [(int(t[0]), int(t[1]), int(t[2]), int(t[3]), values(t[4:]))
             for t in map(str.split, lines[1 + num_nodes:1 + num_nodes + num_edges])]
    return nodes, edges


def test_real_svmstruct_agrees_with_labelmap_and_segments(
        real: dict[str, CornellDataset]) -> None:
    # The svm-struct node classes were written from the same labelmap: checked here
    # independently of the loader, over every home scene.
    for scene in real["home"]:
        nodes, edges = _naive_svmstruct(real_root() / f"home/svmstruct/datas_{scene.scene}.txt")
        row_of = {int(seg): row for row, seg in enumerate(scene.segment_ids)}
        assert sorted(row_of[seg] for _, seg, _ in nodes) == np.flatnonzero(
            scene.evaluated).tolist()
        for class_id, seg, bits in nodes:
            assert scene.labels[row_of[seg]] == class_id - 1
            np.testing.assert_array_equal(scene.binned_node_features[row_of[seg]], bits)
        assert np.isnan(scene.binned_node_features[~scene.evaluated]).all()
        assert scene.edges.shape == (len(edges), 2)
        assert scene.edge_features.shape == (len(edges), NUM_EDGE_FEATURES)
        for (c1, c2, s1, s2, bits), (a, b), feats in zip(edges, scene.edges,
                                                         scene.edge_features, strict=True):
            assert (scene.segment_ids[a], scene.segment_ids[b]) == (s1, s2)
            assert (scene.labels[a], scene.labels[b]) == (c1 - 1, c2 - 1)
            np.testing.assert_array_equal(feats, bits)
        assert scene.num_assoc == 10
        assert scene.binned_node_features.shape == (scene.num_segments,
                                                    NUM_BINNED_NODE_FEATURES)


def test_real_binned_features_are_stumps_of_the_raw_features(
        real: dict[str, CornellDataset]) -> None:
    # Binned column 10 j + b is a cumulative stump of raw feature j: over all evaluated home
    # segments, the number of set bits of feature j falls as the raw value rises. This
    # ties every binned row to the right raw row (a misaligned row would break it).
    scenes = real["home"].scenes
    raw = np.concatenate([s.node_features[s.evaluated] for s in scenes])
    bits = np.concatenate([s.binned_node_features[s.evaluated] for s in scenes])
    stumps = bits.reshape(len(bits), NUM_NODE_FEATURES, 10)
    assert np.all(np.diff(stumps, axis=2) >= 0)  # cumulative within each feature
    set_bits = stumps.sum(axis=2)
    for j in range(NUM_NODE_FEATURES):
        for tie_break in (set_bits[:, j], -set_bits[:, j]):
            order = np.lexsort((tie_break, raw[:, j]))
            assert np.all(np.diff(set_bits[order, j]) <= 0), real["home"].feature_names[j]


def test_real_edge_quirks(real: dict[str, CornellDataset]) -> None:
    home = real["home"]
    assert sum(len(s.edges) for s in home) == 6330
    unreversed = {}
    for scene in home:
        assert scene.evaluated[scene.edges].all()
        pairs = {tuple(map(int, scene.segment_ids[e])) for e in scene.edges}
        missing = sorted((a, b) for a, b in pairs if (b, a) not in pairs)
        if missing:
            unreversed[scene.scene] = missing
    # The README says both directions are present; two scenes each lack one reverse edge.
    assert unreversed == {1: [(9, 5)], 21: [(7, 5)]}


def test_real_load_is_deterministic(real: dict[str, CornellDataset]) -> None:
    again = load_cornell("home", root=real_root())
    first = real["home"]
    assert again.folds == first.folds and again.class_names == first.class_names
    for a, b in zip(first, again, strict=True):
        assert a.scene == b.scene and a.raw_label_names == b.raw_label_names
        for name in ("segment_ids", "node_features", "labels", "binned_node_features",
                     "edges", "edge_features"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


# The real files, corrupted in a mirror of the data folder (symlinks but for the edited file).


@pytest.fixture
def real_mirror(tmp_path: Path) -> Path:
    root = real_root()
    mirror = tmp_path / "mirror"
    for source in root.rglob("*"):
        target = mirror / source.relative_to(root)
        if source.is_dir():
            target.mkdir(parents=True, exist_ok=True)
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            target.symlink_to(source)
    return mirror


def test_real_mirror_via_env_var(real_mirror: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ROOT_ENV_VAR, str(real_mirror))
    ds = load_cornell("office")
    assert ds.root == real_mirror and (len(ds), ds.num_segments, ds.num_evaluated) == (
        24, 1108, 690)


@pytest.mark.parametrize(("relative", "lineno", "edit", "fragment"), [
    ("home/data_nodefeats.txt", 400, _set_field(20, "NaN"), "non-finite value nan"),
    ("office/data_nodefeats.txt", 1164, _set_field(2, "130"), "unknown raw label id 130"),
    ("home/svmstruct/datas_25.txt", 4, _set_field(1, "999"),
     "segment 999 is not in data_nodefeats.txt"),
    ("home/svmstruct/datas_25.txt", 9, _set_field(3, "12345"),
     "edge refers to segment 12345"),
    ("home/svmstruct/datas_25.txt", 1, lambda line: "7 21 17 10", "header announces"),
], ids=["nan feature", "unknown raw label", "unknown node segment", "unknown edge segment",
        "header edge count"])
def test_real_file_corrupted(real_mirror: Path, relative: str, lineno: int,
                             edit: Callable[[str], str], fragment: str) -> None:
    path = real_mirror / relative
    _edit_line(path, lineno, edit)
    with pytest.raises(ValueError, match=re.escape(fragment)) as error:
        load_cornell(relative.split("/")[0], root=real_mirror)
    _assert_names_line(error, path, lineno)
