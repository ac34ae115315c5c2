"""What the sub-commands share: user errors, reading rooms and model files, JSON out."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

#: Plot kinds of ``ilcrf plot``.
PLOT_KINDS = ("affordances", "relations", "traces", "progress", "analysis", "confusion")


class UserError(Exception):
    """An error caused by the command's input: the one type ``ilcrf`` reports as one line
    (exit status 2). Anything else is a bug and shows its traceback."""


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Report the library's input errors raised inside as :class:`UserError`: a
    ``ValueError`` (bad values, scenes, model files; the message names what), a missing
    file, or a file that cannot be read or written."""
    try:
        yield
    except UserError:
        raise
    except (ValueError, OSError) as error:
        raise UserError(str(error) or type(error).__name__) from error


# ------------------------------------------------------------------------------ data
def load_scenes(spec: str, *, rooms: int | None = None, seed: int = 0) -> list:
    """Rooms named by ``spec``: ``thor`` (the AI2-THOR rooms; ``rooms``: a balanced
    subset), ``synthetic`` (``rooms`` procedural rooms, default 24), a folder of scene
    JSON files, or one JSON file holding a scene or a list of scenes."""
    from ilcrf_pyro.data import load_thor, make_synthetic
    from ilcrf_pyro.data.thor import balanced_subset
    from ilcrf_pyro.scene import Scene

    if spec == "thor":
        with user_errors():
            return balanced_subset(load_thor(), rooms)
    if spec == "synthetic":
        return make_synthetic(rooms or 24, seed=seed)
    path = Path(spec)
    if path.is_dir():
        files = sorted(path.glob("*.json"))
        if not files:
            raise UserError(f"folder {spec!r} holds no .json scene files")
        scenes = [read_scene(f) for f in files]
    elif path.is_file():
        data = read_json(path)
        items = data if isinstance(data, list) else [data]
        scenes = []
        for k, item in enumerate(items):
            try:
                scenes.append(Scene.from_dict(item))
            except ValueError as error:
                raise UserError(f"{spec!r}, scene {k}: {error}") from error
    else:
        raise UserError(f"--data {spec!r}: not 'thor', 'synthetic', a folder or a JSON file")
    if not scenes:
        raise UserError(f"{spec!r} holds no scenes")
    return scenes[:rooms] if rooms else scenes


def read_json(path: Path):
    if not path.is_file():
        raise UserError(f"no such file: {str(path)!r}")
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise UserError(f"{str(path)!r} is not valid JSON ({error})") from error
    except RecursionError:
        raise UserError(f"{str(path)!r}: JSON nested too deeply") from None


def read_scene(path: Path):
    from ilcrf_pyro.scene import Scene

    data = read_json(Path(path))
    try:
        return Scene.from_dict(data)
    except ValueError as error:
        raise UserError(f"{str(path)!r}: not a scene ({error})") from error


# ------------------------------------------------------------------------------ model files
def load_fitted(path: str | os.PathLike):
    """The :class:`~ilcrf_pyro.arrangement.fitted.FittedModel` in a model file (``ilcrf
    fit``)."""
    from ilcrf_pyro.arrangement.fitted import FittedModel

    with user_errors():
        return FittedModel.load(path)


def load_affordances(path: str | os.PathLike):
    """Learned affordances from a model file (``ilcrf fit``) or a
    :meth:`~ilcrf_pyro.learning.LearnedAffordances.save` file."""
    from ilcrf_pyro.arrangement.fitted import MODEL_FORMAT, read_model_record
    from ilcrf_pyro.learning import LearnedAffordances

    with user_errors():
        record = read_model_record(path)
        if record.get("format") == MODEL_FORMAT:
            if record.get("affordances") is None:
                raise UserError(f"{str(path)!r}: model {record['variant'].get('name')!r} has "
                                "no learned affordances (it has no humans)")
            record = record["affordances"]
        return LearnedAffordances.from_dict(record, repr(str(path)))


def check_outputs(outputs: dict[str, str | None], inputs: dict[str, str | None]) -> None:
    """Refuse, before any work, output paths that would fail or destroy something: an
    empty name, an existing folder, a folder that cannot be written or created (missing
    folders are created by the writers), the same file as an input or as another output.
    ``outputs`` / ``inputs`` map option names (``"--out"``) to the user's paths (None:
    not given); a :class:`UserError` names the option and the path as the user typed it."""
    resolved: dict[str, Path] = {}
    for option, text in outputs.items():
        if text is None:
            continue
        if not str(text).strip():
            raise UserError(f"{option}: give a file name (got an empty path)")
        path = Path(text)
        if path.is_dir():
            raise UserError(f"{option} {text}: is a folder; give a file name")
        _check_creatable(option, text, path.absolute().parent)
        # an input that is no file (``--data thor``, a scene id) cannot be overwritten
        existing = {k: v for k, v in inputs.items() if v is not None and Path(v).is_file()}
        for other, given in {**existing, **{k: str(v) for k, v in resolved.items()}}.items():
            if _same_file(path, Path(given)):
                role = "an input" if other in inputs else "another output"
                raise UserError(f"{option} {text}: is the same file as {other} {given} "
                                f"({role}); choose another name")
        resolved[option] = path


def check_output_folder(option: str, text: str) -> None:
    """Refuse, before any work, an output folder that is a file or cannot be created or
    written (a :class:`UserError` naming the option and the path)."""
    if not str(text).strip():
        raise UserError(f"{option}: give a folder name (got an empty path)")
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise UserError(f"{option} {text}: is a file; give a folder")
    _check_creatable(option, text, path.absolute())


def _check_creatable(option: str, text: str, folder: Path) -> None:
    """``folder`` exists and is writable, or can be created (the writers create missing
    folders): its nearest existing ancestor is a writable folder."""
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir():
        raise UserError(f"{option} {text}: {folder} is a file, not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UserError(f"{option} {text}: folder {folder} is not writable")


def _same_file(a: Path, b: Path) -> bool:
    if a.exists() and b.exists():
        return os.path.samefile(a, b)
    return a.resolve() == b.resolve()


@contextlib.contextmanager
def staged_folder(target: Path) -> Iterator[Path]:
    """A temporary folder beside ``target`` for a command's files: on success each is
    moved into ``target`` (created if needed; same-named files replaced), on any error or
    interrupt the folder is removed and ``target`` is as it was (no new file beside old
    ones)."""
    parent = target.absolute().parent
    parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.staged.", dir=parent))
    try:
        yield staging
        target.mkdir(parents=True, exist_ok=True)
        for path in sorted(p for p in staging.rglob("*") if p.is_file()):
            destination = target / path.relative_to(staging)
            destination.parent.mkdir(parents=True, exist_ok=True)
            os.replace(path, destination)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


@contextlib.contextmanager
def staged_files(targets: list[Path]) -> Iterator[dict[Path, Path]]:
    """``{target: temporary path beside it (same suffix)}`` to write the files of one
    command into; all are renamed onto their targets once every one is written, and on
    any error or interrupt none is (the temporary files are removed)."""
    staged = {}
    try:
        for target in targets:
            target.absolute().parent.mkdir(parents=True, exist_ok=True)
            fd, name = tempfile.mkstemp(dir=target.absolute().parent,
                                        prefix=f".{target.stem}.staged.", suffix=target.suffix)
            os.close(fd)
            staged[target] = Path(name)
        yield staged
        for target, path in staged.items():
            os.replace(path, target)
    finally:
        for path in staged.values():
            path.unlink(missing_ok=True)


def write_json(path: Path, payload) -> None:
    """``payload`` as indented JSON, written atomically."""
    write_text(path, json.dumps(payload, indent=1, default=_json_default))


def write_text(path: Path, text: str) -> None:
    """``text`` written atomically (a file that cannot be written is a user error)."""
    from ilcrf_pyro.io import atomic_write_text

    with user_errors():
        atomic_write_text(path, text)


def _json_default(value):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON: {type(value).__name__}")


