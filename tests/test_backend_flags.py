"""--backend and the Ray flags refused in the user's words, before any folder exists, with or without Ray."""

from __future__ import annotations

import sys

import pytest

from graspsim.cli import main

RUN = ["run", "--policy", "oracle", "--objects", "primitives", "--attempts", "1"]


def _exit_code(argv: list[str]) -> int:
    """main's exit code, whether the parser refused (SystemExit) or the command did."""
    try:
        return main(argv)
    except SystemExit as stop:
        return int(stop.code or 0)


@pytest.mark.parametrize(
    ("flags", "said"),
    [
        (["--ray-actors", "2"], "--ray-actors 2: needs --backend ray"),
        (["--ray-address", "127.0.0.1:6379"], "--ray-address '127.0.0.1:6379': needs --backend ray"),
        (["--backend", "spark"], "argument --backend: invalid choice: 'spark'"),
        (["--backend", "ray", "--ray-cpus", "0"], "argument --ray-cpus: must be above 0, got 0"),
    ],
)
def test_a_ray_flag_out_of_place_is_refused_before_any_folder(flags, said, tmp_path, capsys):
    assert _exit_code([*RUN, "--out", str(tmp_path / "r"), *flags]) == 2
    assert said in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_without_ray_installed_the_ray_backend_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray then fails, as where the extra is missing
    for command in (RUN, ["dataset", "generate", "--scenes", "1"]):
        assert main([*command, "--out", str(tmp_path / "r"), "--backend", "ray"]) == 2
        err = capsys.readouterr().err
        assert "--backend ray needs Ray" in err and "pip install 'graspsim[ray]'" in err, err
        assert not (tmp_path / "r").exists()
