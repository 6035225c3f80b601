"""Every command refuses bad input with exit 2 and a one-line message, never a traceback."""

from __future__ import annotations

import argparse
import io
import json
import zipfile
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from flatlands import cli
from flatlands.commands._common import NumberRule
from flatlands.io.release import write_release
from flatlands.observation import Observation


@pytest.fixture(scope="module")
def tiny_release(tmp_path_factory) -> Path:
    """Two valid test observations: a room with the camera's wedge observed."""
    root = tmp_path_factory.mktemp("release")
    observations = []
    for index in range(2):
        valid = np.zeros((256, 256), bool)
        valid[20:236, 10 + index:246] = True
        unobserved = valid.copy()
        unobserved[120:192, 80:176] = False
        floor = valid.copy()
        floor[40:60, 30:50] = False
        observations.append(Observation(
            obs_id=f"b{index}", floor=floor, observed_floor=floor & ~unobserved,
            unobserved=unobserved, valid=valid, split="test", source="ScanNet"))
    write_release(observations, root)
    return root


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _required(parser: argparse.ArgumentParser, tmp: Path) -> list[str]:
    """Syntactically valid values for the required arguments (nothing runs before the
    number rules are checked, so they need not exist)."""
    argv: list[str] = []
    for action in parser._actions:
        if action.option_strings and not action.required:
            continue
        if isinstance(action, argparse._HelpAction):
            continue
        value = action.choices[0] if action.choices else str(tmp / f"x_{action.dest}")
        count = action.nargs if isinstance(action.nargs, int) else 1
        argv += ([action.option_strings[0]] if action.option_strings else []) + [value] * count
    return argv


def _run(argv: list[str]) -> tuple[int, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            status = cli.main(argv)
        except SystemExit as exit_:
            status = exit_.code
    return int(status), out.getvalue() + err.getvalue()


def _numeric_cases() -> list[tuple[str, str, str]]:
    cases = []
    for name, parser in _subparsers().items():
        for action in parser._actions:
            if isinstance(action.type, NumberRule):
                cases += [(name, action.option_strings[0], bad) for bad in action.type.bad_values]
    return cases


def test_every_numeric_option_has_a_rule() -> None:
    loose = [f"{name} {action.option_strings}" for name, parser in _subparsers().items()
             for action in parser._actions if action.type in (int, float)]
    assert loose == []


@pytest.mark.parametrize(("command", "option", "value"), _numeric_cases())
def test_a_bad_number_exits_2_naming_the_option(command, option, value, tmp_path) -> None:
    parser = _subparsers()[command]
    action = next(a for a in parser._actions if option in a.option_strings)
    count = action.nargs if isinstance(action.nargs, int) else 1
    values = [value] + ["1"] * (count - 1)
    status, printed = _run([command, *_required(parser, tmp_path), option, *values])
    assert status == 2
    assert "Traceback" not in printed and option in printed and value in printed
    assert list(tmp_path.iterdir()) == []  # nothing was written


# --------------------------------------------------------------------------- bad files


def _bad_files(tmp: Path) -> dict[str, Path]:
    """A missing, an empty, a truncated and a garbage file of each kind."""
    files = {"missing": tmp / "missing.zip", "empty": tmp / "empty.zip",
             "garbage": tmp / "garbage.zip", "truncated": tmp / "truncated.zip"}
    files["empty"].write_bytes(b"")
    files["garbage"].write_bytes(np.random.default_rng(0).bytes(4096))
    with zipfile.ZipFile(tmp / "whole.zip", "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("test/obs_a/metadata.json", json.dumps({"obs_id": "a"}) * 50)
    whole = (tmp / "whole.zip").read_bytes()
    files["truncated"].write_bytes(whole[: len(whole) // 2])
    return files


def _damaged_release_zip(release: Path, tmp: Path) -> Path:
    """The zip of a valid release with the deflated bytes of one member overwritten: the
    archive opens, its directory is fine, and reading that member fails (zlib or CRC)."""
    path = tmp / "damaged.zip"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for file in sorted(release.rglob("*")):
            if file.is_file():
                archive.write(file, file.relative_to(release).as_posix())
    with zipfile.ZipFile(path) as archive:
        member = next(info for info in archive.infolist() if info.filename.endswith(".png"))
    data = bytearray(path.read_bytes())
    start = member.header_offset + 30 + len(member.filename.encode()) + len(member.extra)
    for offset in range(start + 4, start + min(member.compress_size, 64)):
        data[offset] ^= 0x5A
    path.write_bytes(bytes(data))
    return path


DATA_COMMANDS = {
    "validate": lambda data, out: ["validate", str(data)],
    "pack": lambda data, out: ["pack", str(data), str(out)],
    "evaluate": lambda data, out: ["evaluate", "--data", str(data), "--method", "all_floor",
                                   "--out", str(out), "--quiet"],
    "predict": lambda data, out: ["predict", "--data", str(data), "--method", "all_floor",
                                  "--out", str(out)],
    "train": lambda data, out: ["train", "--method", "unet", "--data", str(data), "--out",
                                str(out), "--steps", "2", "--quiet"],
}


@pytest.mark.parametrize("kind", ["missing", "empty", "truncated", "garbage"])
@pytest.mark.parametrize("command", sorted(DATA_COMMANDS))
def test_a_bad_data_file_exits_2_naming_it(command, kind, tmp_path) -> None:
    data = _bad_files(tmp_path)[kind]
    out = tmp_path / "out"
    status, printed = _run(DATA_COMMANDS[command](data, out))
    assert status == 2, printed
    assert "Traceback" not in printed and data.name in printed
    assert not out.exists() or list(out.iterdir()) == []


@pytest.mark.parametrize("command", sorted(DATA_COMMANDS))
def test_a_damaged_member_of_a_release_zip_exits_2(command, tmp_path, tiny_release) -> None:
    data = _damaged_release_zip(tiny_release, tmp_path)
    out = tmp_path / "out"
    argv = DATA_COMMANDS[command](data, out)
    status, printed = _run(argv)
    assert status == 2 and "damaged.zip" in printed and "Traceback" not in printed, printed
    assert not out.exists() or list(out.iterdir()) == []
    if command != "train":  # skipping the damaged observation, the others go on
        status, printed = _run([*argv, "--skip-invalid"])
        assert status in (0, 2) and "Traceback" not in printed, printed


@pytest.mark.parametrize("kind", ["missing", "empty", "truncated", "garbage"])
def test_a_bad_checkpoint_exits_2_naming_the_file(kind, tmp_path, tiny_release) -> None:
    model = tmp_path / "model"
    if kind != "missing":
        model.mkdir()
        config = {"format": "flatlands-model/1", "method": "unet", "model": {},
                  "resolution": 64, "train": None}
        (model / "config.json").write_text(json.dumps(config))
        weights = {"empty": b"", "truncated": b"\x10\x00\x00\x00\x00\x00\x00\x00{\"a\":",
                   "garbage": np.random.default_rng(1).bytes(512)}[kind]
        (model / "model.safetensors").write_bytes(weights)
    out = tmp_path / "out"
    status, printed = _run(["evaluate", "--data", str(tiny_release), "--method", "unet",
                            "--checkpoint", str(model), "--out", str(out), "--quiet"])
    assert status == 2, printed
    assert "Traceback" not in printed and "model" in printed
    assert not out.exists() or list(out.iterdir()) == []


@pytest.mark.parametrize("content", ["", "{", "[1, 2]", '{"format": "other"}'])
def test_a_bad_model_config_exits_2_naming_config_json(content, tmp_path, tiny_release) -> None:
    model = tmp_path / "model"
    model.mkdir()
    (model / "config.json").write_text(content)
    (model / "model.safetensors").write_bytes(b"")
    status, printed = _run(["evaluate", "--data", str(tiny_release), "--method", "unet",
                            "--checkpoint", str(model), "--out", str(tmp_path / "out")])
    assert status == 2 and "Traceback" not in printed and "config.json" in printed


@pytest.mark.parametrize("argv", [
    ["evaluate", "--method", "no_such_method"],
    ["predict", "--method", "no_such_method"],
])
def test_an_unknown_method_exits_2(argv, tmp_path, tiny_release) -> None:
    status, printed = _run([*argv, "--data", str(tiny_release), "--out", str(tmp_path / "o")])
    assert status == 2 and "Traceback" not in printed and "no_such_method" in printed
    assert not (tmp_path / "o").exists() or list((tmp_path / "o").iterdir()) == []


def test_a_broken_run_json_exits_2(tmp_path, tiny_release) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "run.json").write_text("{not json")
    status, printed = _run(["evaluate", "--data", str(tiny_release), "--method", "all_floor",
                            "--out", str(out), "--quiet"])
    assert status == 2 and "Traceback" not in printed and "run.json" in printed


def _bad_results(tmp: Path, kind: str) -> Path:
    """A results argument (an evaluate output folder) that is missing, an empty file, a
    folder with a truncated summary.json, or a garbage file."""
    path = tmp / f"results_{kind}"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "garbage":
        path.write_bytes(np.random.default_rng(2).bytes(300))
    elif kind == "truncated":
        path.mkdir()
        (path / "summary.json").write_text('{"method": "all_floor", "n": ')
        (path / "per_observation.csv").write_text("obs_id,split\na1,te")
    return path


@pytest.mark.parametrize("kind", ["missing", "empty", "truncated", "garbage"])
@pytest.mark.parametrize("command", ["report", "compare"])
def test_a_bad_results_argument_exits_2_naming_it(command, kind, tmp_path) -> None:
    results = _bad_results(tmp_path, kind)
    out = tmp_path / "out"
    argv = (["report", str(results), "--out", str(out)] if command == "report"
            else ["evaluate", "--compare", str(results), "--out", str(out)])
    status, printed = _run(argv)
    assert status == 2 and "Traceback" not in printed and results.name in printed, printed
    assert not out.exists()


SCENE_COMMANDS = {  # PATH and OUT are filled in
    **{f"build-{kind}": ["build", "--from", kind, "PATH", "--out", "OUT", "--quiet"]
       for kind in ("mesh", "pointcloud", "zind", "rosmap")},
    **{f"e2e-{kind}": ["e2e", "--from", kind, "PATH", "--methods", "all_floor", "--out", "OUT",
                       "--quiet"] for kind in ("mesh", "zind", "rosmap")},
    "multisolution": ["multisolution", "--data", "PATH", "--methods", "all_floor", "--out",
                      "OUT", "--quiet"],
    "benchmark": ["benchmark", "--data", "PATH", "--methods", "all_floor", "--out", "OUT",
                  "--quiet"],
}


@pytest.mark.parametrize("kind", ["missing", "empty", "truncated", "garbage"])
@pytest.mark.parametrize("command", sorted(SCENE_COMMANDS))
def test_a_bad_scene_or_data_file_exits_2_naming_it(command, kind, tmp_path) -> None:
    """A scene file no reader can read (a build of only that file makes nothing), or data
    that is no store or release: exit 2 naming the file, and no output folder left that
    would refuse the corrected retry as "other settings"."""
    path = _bad_files(tmp_path)[kind]
    out = tmp_path / "out"
    names = {"PATH": str(path), "OUT": str(out)}
    status, printed = _run([names.get(item, item) for item in SCENE_COMMANDS[command]])
    assert status == 2, printed
    assert "Traceback" not in printed and path.name in printed, printed
    assert not out.exists()


def test_a_benchmark_that_fails_before_any_result_leaves_no_plan(tmp_path, tiny_release) -> None:
    out = tmp_path / "out"
    argv = ["benchmark", "--data", str(tiny_release), "--methods", "all_floor", "--out",
            str(out), "--quiet", "--title", "t"]
    status, printed = _run([*argv, "--split", "val"])  # the release has test observations only
    assert status == 2 and "Traceback" not in printed and "val" in printed, printed
    assert not out.exists()
    status, printed = _run(argv)  # the corrected retry is not refused as "other settings"
    assert status == 0, printed
    assert (out / "benchmark.json").is_file() and (out / "report").is_dir()


@pytest.mark.parametrize("state", ["build", "benchmark", "evaluate-part"])
def test_a_damaged_state_file_in_out_exits_2_naming_it(state, tmp_path, tiny_release) -> None:
    """The files a resumable command keeps in OUT (its settings, a finished batch): a
    damaged one is named with what to do, never a traceback."""
    out = tmp_path / "out"
    if state == "build":
        damaged = out / ".build" / "config.json"
        argv = ["build", "--from", "procedural", "--scenes", "1", "--out", str(out), "--quiet"]
    elif state == "benchmark":
        damaged = out / "benchmark.json"
        argv = ["benchmark", "--data", str(tiny_release), "--methods", "all_floor", "--out",
                str(out), "--quiet"]
    else:
        argv = ["evaluate", "--data", str(tiny_release), "--method", "all_floor", "--out",
                str(out), "--batch-size", "1", "--quiet"]
        assert _run(argv)[0] == 0
        (out / "summary.json").unlink()  # as if killed before the end
        damaged = out / "parts" / "part_000000000.json"
    damaged.parent.mkdir(parents=True, exist_ok=True)
    damaged.write_bytes(b'{"settings": ')
    status, printed = _run(argv)
    assert status == 2 and "Traceback" not in printed, printed
    assert damaged.name in printed and "not readable JSON" in printed, printed


# --------------------------------------------------------------------------- bad outputs

OUTPUT_COMMANDS = {  # DATA and OUT are filled in
    **{name: [word.replace("{data}", "DATA").replace("{out}", "OUT")
              for word in build(Path("{data}"), Path("{out}"))]
       for name, build in DATA_COMMANDS.items() if name not in ("validate", "pack", "train")},
    "compare": ["evaluate", "--compare", "EVALUATION", "--out", "OUT"],
    "report": ["report", "EVALUATION", "--out", "OUT"],
    "build": ["build", "--from", "procedural", "--scenes", "1", "--out", "OUT", "--quiet"],
    "benchmark": ["benchmark", "--data", "DATA", "--methods", "all_floor", "--out", "OUT",
                  "--quiet"],
    "demo": ["demo", "--method", "all_floor", "--out", "OUT"],
    "e2e": ["e2e", "--from", "procedural", "--scenes", "1", "--methods", "all_floor", "--out",
            "OUT", "--quiet"],
    "e2e-trajectory": ["e2e", "--from", "procedural", "--scenes", "1", "--trajectory",
                       "--methods", "all_floor", "--out", "OUT", "--quiet"],
}


@pytest.fixture(scope="module")
def evaluation(tmp_path_factory, tiny_release) -> Path:
    out = tmp_path_factory.mktemp("evaluation") / "all_floor"
    assert _run(["evaluate", "--data", str(tiny_release), "--method", "all_floor", "--out",
                 str(out), "--quiet"])[0] == 0
    return out


@pytest.mark.parametrize("under", [False, True], ids=["a file", "under a file"])
@pytest.mark.parametrize("command", sorted(OUTPUT_COMMANDS))
def test_an_output_path_that_is_a_file_exits_2_and_keeps_the_file(
        command, under, tmp_path, tiny_release, evaluation) -> None:
    file = tmp_path / "notes.txt"
    file.write_text("mine\n")
    out = file / "sub" if under else file
    values = {"DATA": str(tiny_release), "OUT": str(out), "EVALUATION": str(evaluation)}
    status, printed = _run([values.get(word, word) for word in OUTPUT_COMMANDS[command]])
    assert status == 2 and "Traceback" not in printed, printed
    assert "notes.txt" in printed and ("not a folder" in printed or "is a file" in printed)
    assert file.read_text() == "mine\n"


@pytest.mark.parametrize("command", ["demo", "report"])
def test_a_folder_of_other_files_is_not_replaced(command, tmp_path, evaluation) -> None:
    """``--overwrite`` (and report's replacing) takes an earlier output of the command only:
    a folder of a user's own files, or the current folder, is refused and left as it was."""
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("chapter 1\n")
    argv = {"demo": ["demo", "--method", "all_floor", "--overwrite", "--out"],
            "report": ["report", str(evaluation), "--out"]}[command]
    status, printed = _run([*argv, str(mine)])
    assert status == 2 and "Traceback" not in printed
    assert f"{mine}: holds files that are not a flatlands {command} output" in printed
    assert [path.name for path in mine.iterdir()] == ["thesis.tex"]
    status, printed = _run([*argv, str(mine / "..")])
    assert status == 2 and "not a flatlands" in printed
    # an earlier output of the command itself is replaced
    assert _run([*argv, str(tmp_path / "fresh")])[0] == 0
    assert _run([*argv, str(tmp_path / "fresh")])[0] == 0


@pytest.mark.parametrize("trajectory", [[], ["--trajectory"]], ids=["chain", "trajectory"])
def test_e2e_refuses_a_folder_of_other_files_before_any_work(trajectory, tmp_path,
                                                            evaluation) -> None:
    """An evaluate output is not an e2e output: its per_observation.csv was overwritten."""
    before = (evaluation / "per_observation.csv").read_bytes()
    status, printed = _run(["e2e", "--from", "procedural", "--scenes", "1", *trajectory,
                            "--methods", "all_floor", "--out", str(evaluation), "--quiet"])
    assert status == 2 and "holds files that are not a flatlands e2e" in printed, printed
    assert (evaluation / "per_observation.csv").read_bytes() == before


def test_fuse_checks_its_out_before_any_frame(tmp_path) -> None:
    for out in (tmp_path / "notes.txt", tmp_path / "mine"):
        if out.name == "mine":
            out.mkdir()
            (out / "thesis.tex").write_text("x")
        else:
            out.write_text("x")
        status, printed = _run(["fuse", str(tmp_path / "no_frames"), "--trajectory",
                                str(tmp_path / "t.txt"), "--out", str(out), "--overwrite"])
        assert status == 2 and f"{out}: " in printed and "no_frames" not in printed, printed


def test_the_current_folder_is_never_an_output_to_replace(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "keep.txt").write_text("x")
    for out in (".", str(tmp_path), ".."):
        status, printed = _run(["demo", "--method", "all_floor", "--overwrite", "--out", out])
        assert status == 2 and "is the current folder or holds it" in printed, printed
    assert (tmp_path / "keep.txt").read_text() == "x"


def test_an_interrupted_command_says_so_in_one_line(monkeypatch) -> None:
    from flatlands.commands import methods

    def interrupted(args) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr(methods, "run", interrupted)
    status, printed = _run(["methods"])
    assert status == 130 and printed == "\nflatlands methods: interrupted\n"


@pytest.mark.parametrize("error", [MemoryError("Unable to allocate 48.8 GiB for an array"),
                                   RuntimeError("[enforce fail at alloc_cpu.cpp:117] "
                                                "DefaultCPUAllocator: can't allocate memory")])
def test_running_out_of_memory_says_so_in_one_line(error, monkeypatch) -> None:
    from flatlands.commands import methods

    def too_big(args) -> int:
        raise error

    monkeypatch.setattr(methods, "run", too_big)
    status, printed = _run(["methods"])
    assert status == 2 and printed.startswith("flatlands methods: error: out of memory (")
    assert str(error).split(":")[0] in printed and printed.count("\n") == 1


def test_another_runtime_error_is_not_hidden(monkeypatch) -> None:
    from flatlands.commands import methods

    def broken(args) -> int:
        raise RuntimeError("a bug")

    monkeypatch.setattr(methods, "run", broken)
    with pytest.raises(RuntimeError, match="a bug"):
        _run(["methods"])


@pytest.mark.parametrize("value, rule", [("bogus", "must be a torch device"),
                                         ("cuda:99", "cuda:99")])
@pytest.mark.parametrize("command", ["complete", "fuse"])
def test_a_device_this_machine_lacks_exits_2_before_anything_loads(command, value, rule,
                                                                   tmp_path) -> None:
    status, printed = _run([command, str(tmp_path / "x"), "--device", value, "--out",
                            str(tmp_path / "o")])
    assert status == 2 and "argument --device" in printed and rule in printed, printed
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("row, rule", [("b9,test", "row of b9 has fewer cells than the header"),
                                       (None, "row of b0 has more cells than the header")])
def test_a_damaged_row_of_an_evaluation_is_named(row, rule, tmp_path, evaluation) -> None:
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    for path in evaluation.iterdir():
        if path.is_file():
            (damaged / path.name).write_bytes(path.read_bytes())
    csv_path = damaged / "per_observation.csv"
    lines = csv_path.read_text().splitlines()
    lines = [*lines, row] if row is not None else [lines[0], lines[1] + ",7", *lines[2:]]
    csv_path.write_text("\n".join(lines) + "\n")
    status, printed = _run(["report", str(damaged), "--out", str(tmp_path / "r")])
    assert status == 2 and printed.strip().endswith(f"{csv_path}: {rule}"), printed


@pytest.mark.parametrize("argv, rule", [
    (["build", "--from", "procedural", "scenes/", "--scenes", "1"],
     "--from procedural generates its scenes and reads no PATH (got 'scenes/')"),
    (["e2e", "--from", "procedural", "--scenes", "1", "--frames", "3"],
     "--frames is for --trajectory"),
    (["e2e", "--from", "procedural", "--scenes", "1", "--odometry-noise", "0.1", "1"],
     "--odometry-noise is for --trajectory"),
])
def test_an_option_the_command_would_ignore_is_refused(argv, rule, tmp_path) -> None:
    status, printed = _run([*argv, "--out", str(tmp_path / "out"), "--quiet"])
    assert status == 2 and printed.rstrip().endswith(rule), printed
    assert list(tmp_path.iterdir()) == []


def test_an_interrupt_while_the_commands_load_says_so_in_one_line(monkeypatch) -> None:
    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    status, printed = _run(["methods"])
    assert status == 130 and printed == "flatlands: interrupted\n"


def test_a_folder_of_other_files_is_named_so_with_or_without_overwrite(tmp_path) -> None:
    """Not "use --overwrite", which would then be refused as well."""
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    for extra in ([], ["--overwrite"]):
        status, printed = _run(["demo", "--method", "all_floor", "--out", str(mine), *extra])
        assert status == 2 and "holds files that are not a flatlands demo output" in printed
        assert "use --overwrite" not in printed


def test_compare_refuses_the_options_of_a_run(tmp_path, evaluation) -> None:
    status, printed = _run(["evaluate", "--compare", str(evaluation), "--method", "all_floor"])
    assert status == 2
    assert "--compare combines finished runs; it takes no --method" in printed


@pytest.mark.parametrize("command, marker", [("evaluate", "run.json"),
                                             ("predict", "predictions.json")])
def test_evaluate_and_predict_resume_only_their_own_folder(command, marker, tmp_path,
                                                           tiny_release) -> None:
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    status, printed = _run(DATA_COMMANDS[command](tiny_release, mine))
    assert status == 2
    assert (f"{mine}: holds files that are not a flatlands {command} output (no {marker})"
            in printed)
    assert [path.name for path in mine.iterdir()] == ["notes.txt"]
