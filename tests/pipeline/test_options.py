"""Stage options defined once: flags and TOML keys are made from each stage's ``Config`` (:mod:`artraj.pipeline.options`)."""

from __future__ import annotations

import argparse
import dataclasses
import enum
import sys
from enum import StrEnum
from pathlib import Path

import pytest

from artraj.pipeline import options as O
from artraj.pipeline.cli import build_parser, main
from artraj.pipeline.errors import InputError
from artraj.pipeline.runner import STAGE_NAMES, resolve_config, stage_defaults, stage_modules

#: flags a stage has besides its Config's (not options of a run: where to read and write)
NOT_OPTIONS = {"export": {"--out"}}


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices  # noqa: SLF001


def test_every_stage_has_a_config_and_run_stage():
    assert set(stage_modules()) == set(STAGE_NAMES[1:])
    for stage, module in stage_modules().items():
        assert dataclasses.is_dataclass(module.Config) and callable(module.run_stage), stage
        with pytest.raises(TypeError):
            module.Config(*[None])  # keyword-only


@pytest.mark.parametrize("stage", STAGE_NAMES[1:])
def test_flags_and_toml_keys_are_the_fields(stage):
    cls = stage_modules()[stage].Config
    fields = [f.name for f in dataclasses.fields(cls)]
    parser = _subparsers(build_parser())[stage]
    flags = {s for a in parser._actions for s in a.option_strings if s.startswith("--")}  # noqa: SLF001
    assert flags - {"--help"} == {"--" + f.replace("_", "-") for f in fields} | NOT_OPTIONS.get(stage, set())
    assert list(stage_defaults()[stage]) == [f.replace("_", "-") for f in fields]
    # the parser's defaults are the dataclass's, and its Config the default one
    args = parser.parse_args(["somewhere"])
    assert O.config_from_args(cls, args) == cls()
    assert O.config_from_dict(cls, O.config_to_dict(cls()), where=stage) == cls()


def test_a_changed_field_default_changes_the_flag_and_the_key():
    @dataclasses.dataclass(frozen=True, kw_only=True)
    class Config:
        sigma_px: float = O.option(2.0, "noise (default %(default)g px)")

    p = argparse.ArgumentParser()
    O.add_dataclass_arguments(p, Config)
    assert "noise (default 2 px)" in p.format_help()
    assert p.parse_args([]).sigma_px == 2.0 and O.config_to_dict(Config()) == {"sigma-px": 2.0}


class Colour(StrEnum):
    RED = "red"
    GREEN = "green"


@dataclasses.dataclass(frozen=True, kw_only=True)
class Toy:
    colour: Colour = O.option(Colour.RED, "which", choices=(Colour.GREEN, Colour.RED))
    count: int | None = O.option(None, "how many")
    scale: float = O.option(1.0)
    where: Path | None = O.option(None, metavar="FILE")
    unit: str = O.option("m", choices=("m", "cm"))
    names: str = O.option("a,b")
    no_fuss: bool = O.option(False, "be quiet")


def test_the_generator_on_every_kind_of_field():
    p = argparse.ArgumentParser()
    O.add_dataclass_arguments(p, Toy)
    text = p.format_help()
    assert "--colour {green,red}" in text and "--unit {m,cm}" in text and "--where FILE" in text
    args = p.parse_args(["--colour", "green", "--count", "3", "--scale", "2", "--where", "x.npz", "--no-fuss"])
    toy = O.config_from_args(Toy, args)
    assert toy == Toy(colour=Colour.GREEN, count=3, scale=2.0, where=Path("x.npz"), no_fuss=True)
    assert type(toy.colour) is Colour
    assert O.config_to_dict(toy) == {"colour": "green", "count": 3, "scale": 2.0, "where": "x.npz", "unit": "m",
                                     "names": "a,b", "no-fuss": True}
    with pytest.raises(SystemExit):
        p.parse_args(["--colour", "blue"])
    # TOML: keys with - or _, ints for floats, a list for a comma-separated string
    toy = O.config_from_dict(Toy, {"no_fuss": True, "scale": 3, "names": ["x", "y"]}, where="f.toml: toy")
    assert toy.no_fuss is True and toy.scale == 3.0 and type(toy.scale) is float and toy.names == "x,y"


@pytest.mark.parametrize("table, message", [
    ({"colours": "red"}, r"f.toml: toy.colours: unknown option; expected one of colour, count, scale"),
    ({"colour": "blue"}, r"f.toml: toy.colour: 'blue': expected one of green, red"),
    ({"count": 2.5}, r"f.toml: toy.count: 2.5: expected an integer"),
    ({"count": "many"}, r"f.toml: toy.count: 'many': expected an integer"),
    ({"scale": True}, r"f.toml: toy.scale: True: expected a number"),
    ({"no-fuss": "yes"}, r"f.toml: toy.no-fuss: 'yes': expected true or false"),
    ({"unit": ["m"]}, r"f.toml: toy.unit: \['m'\]: expected one of m, cm"),
])
def test_a_bad_key_or_value_is_an_input_error_naming_it(table, message):
    with pytest.raises(InputError, match=message):
        O.config_from_dict(Toy, table, where="f.toml: toy")


def test_a_bool_option_is_a_flag_that_sets_it():
    @dataclasses.dataclass(frozen=True, kw_only=True)
    class Bad:
        refine: bool = O.option(True)

    with pytest.raises(TypeError, match="default False"):
        O.add_dataclass_arguments(argparse.ArgumentParser(), Bad)


class _PlainEnum(enum.Enum):
    A = "a"


def test_an_enum_option_is_a_str_enum():
    """A flag's and a TOML value is a string: a plain Enum could not take its own default back."""

    @dataclasses.dataclass(frozen=True, kw_only=True)
    class Bad:
        kind: _PlainEnum = O.option(_PlainEnum.A)

    with pytest.raises(TypeError, match="StrEnum"):
        O.add_dataclass_arguments(argparse.ArgumentParser(), Bad)


def test_a_bad_value_in_the_configuration_is_exit_2_naming_the_option(tmp_path, capsys):
    assert main(["config", "--set", "limbs.prior=bogus"]) == 2
    assert "--set: limbs.prior: 'bogus': expected one of learned, anatomical, none" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text('[smooth]\nsmoothing = "lots"\n')
    assert main(["config", "--config", str(bad)]) == 2
    assert f"{bad}: smooth.smoothing: 'lots': expected a number" in capsys.readouterr().err
    cfg = resolve_config(None, ["smooth.sigma_px=3", "smooth.no-marginals=true", "cameras.loop-detection=v.bin"])
    assert cfg["smooth"].sigma_px == 3.0 and cfg["smooth"].no_marginals is True
    assert cfg["cameras"].loop_detection == Path("v.bin")


def test_run_height_reaches_root_limbs_and_export(monkeypatch, tmp_path):
    import artraj.pipeline.runner

    seen = {}

    def run_pipeline(input_path, run_dir, cfg, **kw):
        seen.update(cfg)
        return []

    monkeypatch.setattr(artraj.pipeline.runner, "run_pipeline", run_pipeline)
    assert main(["run", str(tmp_path), "--out", str(tmp_path / "run"), "--height-m", "1.62"]) == 0
    assert seen["root"].height_m == seen["limbs"].height_m == seen["export"].height_m == 1.62


def test_a_command_that_does_not_import_is_an_error(monkeypatch, tmp_path, capsys):
    import artraj.pipeline.cli

    (tmp_path / "broken_stage_xyz.py").write_text("import no_such_module_xyz\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(artraj.pipeline.cli.COMMANDS, "broken", ("broken_stage_xyz", "a command being written"))
    with pytest.raises(artraj.pipeline.cli.BrokenCommand, match="artraj broken: module broken_stage_xyz does not import"):
        build_parser()
    assert main(["--help"]) == 1
    assert "no_such_module_xyz" in capsys.readouterr().err
    sys.modules.pop("broken_stage_xyz", None)
