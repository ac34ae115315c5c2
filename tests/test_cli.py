"""The ``ilcrf`` command line, driven through subprocesses as a user would."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest

from ilcrf_pyro.diagnostics import unmixed

COMMANDS = ("demo", "fit", "arrange", "label", "compare", "data", "plot")
PNG = b"\x89PNG\r\n\x1a\n"


def run_cli(*args: str, env: dict | None = None, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ilcrf_pyro", *args], capture_output=True,
                          text=True, timeout=300, cwd=cwd,
                          env={**os.environ, "OMP_NUM_THREADS": "1", **(env or {})})


def assert_png(path, min_size=5_000):
    assert path.read_bytes()[:8] == PNG and path.stat().st_size > min_size, path


def finite_numbers(value):
    """Every number in a JSON value (None allowed: undefined statistics)."""
    if isinstance(value, dict):
        for item in value.values():
            yield from finite_numbers(item)
    elif isinstance(value, list):
        for item in value:
            yield from finite_numbers(item)
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        yield value


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """A tiny ILCRF model file and a synthetic scene JSON."""
    from ilcrf_pyro.data import make_synthetic

    folder = tmp_path_factory.mktemp("cli")
    result = run_cli("fit", "--data", "synthetic", "--rooms", "6", "--iterations", "2",
                     "--model", "models/ilcrf.toml", "--out", str(folder / "model.pt"),
                     "--quiet")
    assert result.returncode == 0, result.stderr
    scene = make_synthetic(6)[1]  # an office with a laptop and books
    scene.save(folder / "scene.json")
    return folder


def test_demo_writes_every_promised_file(tmp_path):
    result = run_cli("demo", "--out", str(tmp_path), "--quick", "--quiet")
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    rows = {(r["source"], r["room_type"]): r for r in summary["table"]}
    assert rows[("synthetic", "all")]["scenes"] == 8
    assert rows[("ai2thor", "all")]["scenes"] == 195
    assert rows[("ai2thor", "kitchen")]["scenes"] == 30
    for name in ("affordances", "relations", "learning_progress", "learning_traces",
                 "arrangement_ilcrf", "arrangement_obj", "confusion", "rooms_top"):
        assert summary["figures"][name] == f"{name}.png"
        assert_png(tmp_path / f"{name}.png")
        assert f"]({name}.png)" in (tmp_path / "report.md").read_text()
    assert (tmp_path / "arranged.glb").read_bytes()[:4] == b"glTF"
    assert (tmp_path / "model.pt").stat().st_size > 0
    assert (tmp_path / "arranged_scene.json").is_file()
    numbers = list(finite_numbers({k: summary[k] for k in ("timings", "arrangement",
                                                           "labeling", "learning")}))
    assert numbers and all(math.isfinite(v) for v in numbers)
    assert set(summary["arrangement"]["errors"]) == {"ilcrf", "obj"}
    for errors in summary["arrangement"]["errors"].values():
        assert errors["location_m"] >= 0 and errors["height_m"] >= 0
    assert 0 <= summary["labeling"]["accuracy"] <= 100
    stats = summary["diagnostics"]["summary"]
    assert math.isfinite(stats["log_joint"]["rhat"]) and stats["log_joint"]["ess_bulk"] > 0
    warned = "the chains have not mixed" in (tmp_path / "report.md").read_text()
    assert warned == bool(unmixed(stats))
    assert set(summary["timings"]) >= {"learn_s", "arrange_s", "label_s", "diagnostics_s",
                                       "total_s"}
    assert "room_type" in result.stdout and "ai2thor" in result.stdout


def test_demo_is_deterministic_in_seed(tmp_path):
    # a light re-run of the cheap steps: same seed, same arrangement numbers
    outs = []
    for k in range(2):
        out = tmp_path / str(k)
        result = run_cli("demo", "--out", str(out), "--synthetic", "4", "--quiet",
                         "--iterations", "1", "--sweeps", "4", "--label-rooms", "2",
                         "--epochs", "1", "--diag-sweeps", "4", "--workers", "1")
        assert result.returncode == 0, result.stderr
        summary = json.loads((out / "summary.json").read_text())
        outs.append((summary["arrangement"], summary["labeling"]["accuracy"],
                     summary["learning"]["log_joint_trace"]))
    assert outs[0] == outs[1]


@pytest.mark.parametrize("command", COMMANDS)
def test_help_for_every_command(command):
    result = run_cli(command, "--help")
    assert result.returncode == 0
    assert ("--json" if command == "data" else "--out") in result.stdout
    assert command in run_cli("--help").stdout


def test_fit_then_arrange_round_trip(fitted, tmp_path):
    out = tmp_path / "result.json"
    result = run_cli("arrange", "--model", str(fitted / "model.pt"), "--scene",
                     str(fitted / "scene.json"), "--objects", "laptop,book", "--out", str(out),
                     "--glb", str(tmp_path / "r.glb"), "--png", str(tmp_path / "r.png"),
                     "--scene-out", str(tmp_path / "arranged.json"), "--sweeps", "6")
    assert result.returncode == 0, result.stderr
    payload = json.loads(out.read_text())
    assert payload["model"] == "ilcrf" and payload["device"] == "cpu"
    assert [p["category"] for p in payload["placements"]] == ["laptop", "book"]
    for placed in payload["placements"]:
        assert len(placed["position"]) == 3 and all(map(math.isfinite, placed["position"]))
        assert 0 < placed["density"]["mass_within_0.25m"] <= 1 + 1e-9
        assert sum(t["p"] for t in placed["density"]["top"]) <= 1 + 1e-9
    assert (tmp_path / "r.glb").read_bytes()[:4] == b"glTF"
    assert_png(tmp_path / "r.png")
    from ilcrf_pyro.scene import Scene

    arranged = Scene.from_json(tmp_path / "arranged.json")
    assert sum(o.id.startswith("arranged_") for o in arranged.objects) == 2
    again = run_cli("arrange", "--model", str(fitted / "model.pt"), "--scene",
                    str(fitted / "scene.json"), "--objects", "laptop,book", "--out",
                    str(tmp_path / "again.json"), "--sweeps", "6", "--device", "cpu")
    assert again.returncode == 0, again.stderr
    # byte-reproducible, and --device cpu is the default
    assert out.read_bytes() == (tmp_path / "again.json").read_bytes()
    assert "arranged in" in again.stdout  # the time is printed, not stored


def test_arrange_takes_the_answer_rule(fitted, tmp_path):
    """--answer expected_error reaches the arrangement (recorded in the settings; the
    density summary is the default run's: the same chain, another rule; the rule itself
    is checked in tests/test_arrange.py); a rule that does not exist is a one-line error
    naming the setting, and no file is written."""
    common = ["--model", str(fitted / "model.pt"), "--scene", str(fitted / "scene.json"),
              "--objects", "laptop,book", "--sweeps", "6"]
    modal = run_cli("arrange", *common, "--out", str(tmp_path / "mode.json"))
    bayes = run_cli("arrange", *common, "--out", str(tmp_path / "bayes.json"), "--answer",
                    "expected_error")
    assert modal.returncode == 0 and bayes.returncode == 0, bayes.stderr
    mode, expected = (json.loads((tmp_path / f"{name}.json").read_text())
                      for name in ("mode", "bayes"))
    assert expected["settings"]["answer"] == "expected_error"
    assert "answer" not in mode["settings"]
    for a, b in zip(mode["placements"], expected["placements"], strict=True):
        assert a["density"]["top"] == b["density"]["top"]  # the same chain, another rule
    bad = run_cli("arrange", *common, "--out", str(tmp_path / "bad.json"), "--answer", "median")
    assert bad.returncode == 2
    assert "answer must be one of" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "bad.json").exists()


def test_arrange_takes_the_context_weight(fitted, tmp_path):
    """--context-weight reaches the arrangement (recorded in the settings; its effect on
    the chain is checked in tests/test_arrange.py); a negative weight is a one-line error
    naming the setting, and no file is written."""
    common = ["--model", str(fitted / "model.pt"), "--scene", str(fitted / "scene.json"),
              "--objects", "laptop,book", "--sweeps", "6"]
    half = run_cli("arrange", *common, "--out", str(tmp_path / "half.json"),
                   "--context-weight", "0.5")
    assert half.returncode == 0, half.stderr
    assert json.loads((tmp_path / "half.json").read_text())["settings"]["context_weight"] == 0.5
    bad = run_cli("arrange", *common, "--out", str(tmp_path / "bad.json"),
                  "--context-weight", "-1")
    assert bad.returncode == 2
    assert "context_weight must be a finite number >= 0" in bad.stderr
    assert "Traceback" not in bad.stderr and not (tmp_path / "bad.json").exists()


def test_fit_from_a_json_list_and_a_folder(tmp_path):
    from ilcrf_pyro.data import make_synthetic

    scenes = make_synthetic(3)
    (tmp_path / "list.json").write_text(json.dumps([s.to_dict() for s in scenes]))
    folder = tmp_path / "rooms"
    folder.mkdir()
    for scene in scenes:
        scene.save(folder / f"{scene.id}.json")
    for data in (tmp_path / "list.json", folder):
        result = run_cli("fit", "--data", str(data), "--model", "obj", "--out",
                         str(tmp_path / "obj.pt"), "--quiet")
        assert result.returncode == 0, result.stderr
        assert "3 rooms" in result.stderr


def test_label_tiny(tmp_path):
    out = tmp_path / "labels.json"
    result = run_cli("label", "--data", "thor", "--train", "3", "--scene", "bedroom_05",
                     "--out", str(out), "--epochs", "2", "--iterations", "1", "--quiet")
    assert result.returncode == 0, result.stderr
    labels = json.loads(out.read_text())
    assert labels["scene"] == "bedroom_05" and len(labels["train_rooms"]) == 3
    assert "bedroom_05" not in labels["train_rooms"]
    assert 0 <= labels["accuracy"] <= 100
    assert {s["predicted"] for s in labels["segments"]} <= set(labels["classes"])
    plotted = run_cli("plot", "confusion", str(out), "--out", str(tmp_path / "c.png"))
    assert plotted.returncode == 0, plotted.stderr
    assert_png(tmp_path / "c.png")


def test_plot_confusion_from_the_labeling_experiments_json(tmp_path):
    cornell = {"class_names": ["wall", "floor"],
               "rows": {"majority": None, "node_only": {"confusion": [[3, 1], [0, 2]]},
                        "context": None}}
    thor = {"classes": ["wall", "floor"], "confusion": {"appearance_context": [[1, 1], [1, 1]],
                                                        "ilcrf": [[2, 0], [1, 1]]}}
    for name, data in (("cornell_home.json", cornell), ("table2_thor.json", thor)):
        (tmp_path / name).write_text(json.dumps(data))
        plotted = run_cli("plot", "confusion", str(tmp_path / name), "--out",
                          str(tmp_path / f"{name}.png"))
        assert plotted.returncode == 0, plotted.stderr
        assert_png(tmp_path / f"{name}.png")
    (tmp_path / "other.json").write_text(json.dumps({"rows": {}}))
    failed = run_cli("plot", "confusion", str(tmp_path / "other.json"), "--out",
                     str(tmp_path / "x.png"))
    assert failed.returncode == 2 and "holds no confusion matrix" in failed.stderr


def test_compare_quick(tmp_path):
    result = run_cli("compare", "--models", "models/ilcrf.toml", "models/obj.toml", "--data",
                     "synthetic", "--rooms", "4", "--quick", "--iterations", "1", "--out",
                     str(tmp_path), "--quiet")
    assert result.returncode == 0, result.stderr
    table = json.loads((tmp_path / "compare.json").read_text())["table"]["partially_filled"]
    assert set(table) == {"ilcrf", "obj"}
    assert all(math.isfinite(row["location_m"]) for row in table.values())
    markdown = (tmp_path / "compare.md").read_text()
    assert "| ilcrf |" in markdown and "| obj |" in markdown


@pytest.mark.parametrize("kind", ["affordances", "relations", "traces", "progress"])
def test_plot_from_a_model_file(fitted, tmp_path, kind):
    out = tmp_path / f"{kind}.png"
    result = run_cli("plot", kind, str(fitted / "model.pt"), "--out", str(out),
                     "--classes", "laptop,book", "--resolution", "0.2")
    assert result.returncode == 0, result.stderr
    assert_png(out, 2_000)


def test_plot_analysis(tmp_path):
    row = {"location_m": 1.0, "location_std": 0.1, "height_m": 0.2, "height_std": 0.05}
    summary = {"command": "flcrf", "values": [1, 2],
               "table": {"empty": {"flcrf@1": row, "flcrf@2": row, "ilcrf": row}}}
    (tmp_path / "flcrf.json").write_text(json.dumps(summary))
    result = run_cli("plot", "analysis", str(tmp_path / "flcrf.json"), "--out",
                     str(tmp_path / "a.png"))
    assert result.returncode == 0, result.stderr
    assert_png(tmp_path / "a.png")


@pytest.mark.parametrize("args, env, fragment", [
    (["demo", "--synthetic", "0"], None, "positive integer"),
    (["demo", "--quiet"], {"ILCRF_THOR_METADATA": "/nonexistent/metadata.json"},
     "/nonexistent/metadata.json"),
    (["fit", "--model", "no_such_model", "--rooms", "2"], None, "unknown model"),
    (["fit", "--data", "/nonexistent/rooms"], None, "/nonexistent/rooms"),
    (["compare", "--models", "ilcrf", "no_such_model", "--quick"], None, "unknown model"),
    (["label", "--scene", "no_such_room", "--train", "2"], None, "no_such_room"),
    (["fit", "--seed", "-1"], None, "--seed: must lie in [0, 2**63), got -1"),
    (["arrange", "--model", "m.pt", "--scene", "s.json", "--objects", "laptop", "--seed", "-1"],
     None, "--seed: must lie in [0, 2**63), got -1"),
    (["arrange", "--model", "m.pt", "--scene", "s.json", "--objects", "laptop", "--seed",
      str(2 ** 64)], None, "must lie in [0, 2**63)"),
    (["demo", "--seed", "x"], None, "--seed: must be an integer, got x"),
    (["plot", "affordances", "m.pt", "--resolution", "1e-6"], None, "--resolution"),
])
def test_user_errors_are_one_line_without_traceback(tmp_path, args, env, fragment):
    result = run_cli(*args, "--out", str(tmp_path / "out"), env=env)
    assert result.returncode == 2
    assert fragment in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("case", ["missing_model", "not_a_model", "bad_json", "unknown_category",
                                  "missing_scene"])
def test_arrange_errors_are_one_line(fitted, tmp_path, case):
    (tmp_path / "bad.json").write_text("{not json")
    model, scene, objects = fitted / "model.pt", fitted / "scene.json", "laptop"
    fragment = {"missing_model": "no such file", "not_a_model": "not a readable model file",
                "bad_json": "not valid JSON", "unknown_category": "unicorn",
                "missing_scene": "no such file"}[case]
    if case == "missing_model":
        model = tmp_path / "nope.pt"
    elif case == "not_a_model":
        model = scene
    elif case == "bad_json":
        scene = tmp_path / "bad.json"
    elif case == "unknown_category":
        objects = "laptop,unicorn"
    else:
        scene = tmp_path / "nope.json"
    result = run_cli("arrange", "--model", str(model), "--scene", str(scene), "--objects",
                     objects, "--out", str(tmp_path / "r.json"))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], result.stderr
    assert "Traceback" not in result.stderr


def test_debug_shows_the_traceback(fitted, tmp_path):
    result = run_cli("--debug", "arrange", "--model", str(tmp_path / "nope.pt"), "--scene",
                     str(fitted / "scene.json"), "--objects", "laptop")
    assert result.returncode != 0 and "Traceback" in result.stderr


def test_plot_unknown_class(fitted, tmp_path):
    result = run_cli("plot", "affordances", str(fitted / "model.pt"), "--classes", "unicorn",
                     "--out", str(tmp_path / "x.png"))
    assert result.returncode == 2 and "unicorn" in result.stderr
    assert "Traceback" not in result.stderr


def _interruptible() -> None:
    """Popen's ``preexec_fn``: SIGINT back to its default in the child. A test run from a
    background job inherits SIGINT ignored, and Python then leaves it ignored (as it
    should for a user's ``ilcrf fit &``)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _tree(folder) -> dict:
    """Every file under ``folder`` with its bytes (to see that nothing was written)."""
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def _probe_files(work, fitted) -> dict:
    """The files a probe may name, in ``work``: copies of the model and scene, bad scenes
    and a corrupt model (issue 15's list)."""
    import shutil

    import torch

    model, scene = work / "model.pt", work / "scene.json"
    shutil.copyfile(fitted / "model.pt", model)
    shutil.copyfile(fitted / "scene.json", scene)
    (work / "folder").mkdir()
    good = json.loads(scene.read_text())
    for name, edit in (("huge", lambda d: d["furniture"][0]["position"].__setitem__(0, 1e308)),
                       ("digits", lambda d: d["objects"][0]["position"].__setitem__(
                           0, int("9" * 400))),
                       ("stl_mesh", lambda d: d["furniture"][0].__setitem__("mesh", "x.stl"))):
        data = json.loads(json.dumps(good))
        edit(data)
        (work / f"{name}.json").write_text(json.dumps(data))
    (work / "nested.json").write_text('{"a": ' + "[" * 5000 + "]" * 5000 + "}")
    record = torch.load(model, weights_only=True)
    record["context"]["edges"][0] = record["context"]["edges"][0][:3]
    torch.save(record, work / "corrupt.pt")
    return {"model": model, "scene": scene, "work": work}


def _arrange(model="{work}/model.pt", scene="{work}/scene.json", *extra, out="{work}/r.json"):
    return ["arrange", "--model", model, "--scene", scene, "--objects", "laptop", "--out", out,
            *extra]


#: Issue 15's probes: each is exit 2, one line on stderr (holding the fragment), and no
#: file created or changed.
PROBES = {
    "out_is_the_model": (_arrange(out="{work}/model.pt"),
                         "--out {work}/model.pt: is the same file as --model"),
    "out_is_the_scene": (_arrange(out="{work}/scene.json"),
                         "--out {work}/scene.json: is the same file as --scene"),
    "scene_out_is_out": (_arrange("{work}/model.pt", "{work}/scene.json", "--scene-out",
                                  "{work}/r.json"),
                         "--scene-out {work}/r.json: is the same file as --out"),
    "out_is_a_folder": (_arrange(out="{work}/folder"), "--out {work}/folder: is a folder"),
    "out_below_a_file": (_arrange(out="{work}/scene.json/r.json"),
                         "--out {work}/scene.json/r.json: {work}/scene.json is a file"),
    "out_is_empty": (_arrange(out=""), "--out: give a file name"),
    "glb_suffix": (_arrange("{work}/model.pt", "{work}/scene.json", "--glb", "{work}/r.obj"),
                   "--glb {work}/r.obj: the suffix must be one of .glb, .ply"),
    "png_suffix": (_arrange("{work}/model.pt", "{work}/scene.json", "--png", "{work}/r.jpg"),
                   "--png {work}/r.jpg: the suffix must be one of .png"),
    "coordinate_1e308": (_arrange(scene="{work}/huge.json"),
                         "'position' must be a finite number within +-10000"),
    "integer_400_digits": (_arrange(scene="{work}/digits.json"), "(400 characters)"),
    "nested_json": (_arrange(scene="{work}/nested.json"), "JSON nested too deeply"),
    "unsupported_mesh_with_glb": (_arrange("{work}/model.pt", "{work}/stl_mesh.json", "--glb",
                                           "{work}/r.glb"), "field 'mesh' 'x.stl'"),
    "corrupt_model_context": (_arrange(model="{work}/corrupt.pt"),
                              "corrupt model file: field 'context'"),
    "negative_seed": (_arrange("{work}/model.pt", "{work}/scene.json", "--seed", "-1"),
                      "--seed: must lie in [0, 2**63), got -1"),
    "seed_2_to_64": (_arrange("{work}/model.pt", "{work}/scene.json", "--seed",
                              str(2 ** 64)), "--seed: must lie in [0, 2**63)"),
    "device_gpu": (_arrange("{work}/model.pt", "{work}/scene.json", "--device", "gpu"),
                   "--device: device must be a torch device such as 'cpu' or 'cuda'"),
    "device_cuda_99": (_arrange("{work}/model.pt", "{work}/scene.json", "--device", "cuda:99"),
                       "--device: device 'cuda:99'"),
    "fit_device_meta": (["fit", "--data", "synthetic", "--device", "meta"],
                        "--device: device 'meta': ilcrf-pyro runs on 'cpu', 'cuda' or 'mps'"),
    "fit_out_is_the_data": (["fit", "--data", "{work}/scene.json", "--out", "{work}/scene.json"],
                            "--out {work}/scene.json: is the same file as --data"),
    "label_out_is_the_scene": (["label", "--scene", "{work}/scene.json", "--out",
                                "{work}/scene.json"], "is the same file as --scene"),
    "plot_out_is_the_input": (["plot", "affordances", "{work}/model.pt", "--out",
                               "{work}/model.pt"], "is the same file as input 1"),
    "plot_resolution_1e-6": (["plot", "affordances", "{work}/model.pt", "--out", "{work}/a.png",
                              "--resolution", "1e-6"], "--resolution: resolution 1e-06 m"),
    "plot_resolution_0.001": (["plot", "affordances", "{work}/model.pt", "--out",
                               "{work}/a.png", "--resolution", "0.001"],
                              "use a resolution of at least 0.034 m"),
    "compare_out_is_a_file": (["compare", "--data", "synthetic", "--quick", "--models", "obj",
                               "--out", "{work}/scene.json"],
                              "--out {work}/scene.json: is a file; give a folder"),
    "demo_out_is_a_file": (["demo", "--quick", "--out", "{work}/scene.json"],
                           "--out {work}/scene.json: is a file; give a folder"),
    "compare_one_room": (["compare", "--data", "{work}/scene.json", "--models", "obj",
                          "--out", "{work}/cmp"], "1 room(s) cannot make 5 folds"),
}


@pytest.mark.parametrize("case", sorted(PROBES))
def test_a_careless_user_gets_one_line_and_loses_nothing(fitted, tmp_path, case):
    work = tmp_path / "work"
    work.mkdir()
    names = _probe_files(work, fitted)
    args, fragment = PROBES[case]
    before = _tree(work)
    result = run_cli(*[a.format(**names) for a in args], "--quiet")
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment.format(**names) in lines[0], result.stderr
    assert "Traceback" not in result.stderr
    assert _tree(work) == before  # nothing created or changed


@pytest.mark.parametrize("signum, status, word", [(2, 130, "interrupted"),
                                                  (15, 143, "terminated")])
def test_an_interrupted_fit_prints_one_line_and_leaves_no_file(tmp_path, signum, status, word):
    """Ctrl-C (SIGINT) or SIGTERM while fitting: exit 130 / 143, one line, and neither the
    model file nor a temporary file left behind."""
    import time

    out = tmp_path / "out"
    out.mkdir()
    process = subprocess.Popen(
        [sys.executable, "-m", "ilcrf_pyro", "fit", "--data", "synthetic", "--rooms", "24",
         "--iterations", "50", "--quiet", "--out", str(out / "model.pt")],
        stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=os.environ.copy(),
        preexec_fn=_interruptible)
    assert process.stderr.readline().startswith("fitting")  # the work has begun
    time.sleep(1.0)
    process.send_signal(signum)
    _, err = process.communicate(timeout=120)
    assert process.returncode == status, err
    assert err == f"ilcrf fit: {word}\n"
    assert list(out.iterdir()) == []


def test_ctrl_c_inside_a_string_exec_still_exits_130(tmp_path):
    """A Ctrl-C that lands inside a string ``exec`` (a lazy import's dataclass, say) still
    exits 130 under ``python -m``: CPython remembers such an interrupt even once caught and
    would otherwise die by SIGINT (status -2), which the fit above met now and then."""
    probe = tmp_path / "interrupted_in_exec.py"
    probe.write_text(
        "import runpy\n"
        "import ilcrf_pyro.cli.commands as commands\n"
        "def load_scenes(*args, **kwargs):\n"
        "    exec('raise KeyboardInterrupt', {})\n"
        "commands.load_scenes = load_scenes\n"
        "runpy.run_module('ilcrf_pyro', run_name='__main__')\n")
    out = tmp_path / "model.pt"
    result = subprocess.run(
        [sys.executable, "-m", "interrupted_in_exec", "fit", "--data", "synthetic",
         "--out", str(out)],
        capture_output=True, text=True, cwd=tmp_path, env=os.environ.copy(), timeout=120)
    assert result.returncode == 130, result.stderr
    assert result.stderr == "ilcrf fit: interrupted\n"
    assert not out.exists()


def test_an_interrupted_demo_leaves_the_old_folder_as_it_was(tmp_path):
    """The demo writes into a staging folder beside --out and moves its files in only at
    the end: interrupted after model.pt is written, the old folder is untouched and no new
    or temporary file is left."""
    import time

    out = tmp_path / "demo"
    out.mkdir()
    (out / "summary.json").write_text("old")
    (out / "report.md").write_text("old report")
    before = _tree(out)
    process = subprocess.Popen([sys.executable, "-m", "ilcrf_pyro", "demo", "--quick",
                                "--quiet", "--out", str(out)], stderr=subprocess.PIPE,
                               stdout=subprocess.PIPE, text=True, env=os.environ.copy(),
                               preexec_fn=_interruptible)
    deadline = time.monotonic() + 240
    while not list(tmp_path.glob(".demo.staged.*/model.pt")):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.2)
    process.send_signal(2)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130 and err.endswith("ilcrf demo: interrupted\n"), err
    assert _tree(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo"]


def test_an_input_that_is_no_file_is_not_an_output_clash(tmp_path, monkeypatch):
    """``--data thor --out thor`` names a data set and a new file, not one file twice;
    an existing input file is still protected."""
    from ilcrf_pyro.cli.common import UserError, check_outputs

    monkeypatch.chdir(tmp_path)
    check_outputs({"--out": "thor"}, {"--data": "thor"})
    (tmp_path / "rooms.json").write_text("[]")
    with pytest.raises(UserError, match=r"is the same file as --data rooms\.json"):
        check_outputs({"--out": "rooms.json"}, {"--data": "rooms.json"})
