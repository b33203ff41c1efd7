"""Options several commands share, as decorators, and the click types that check their values.

A bad value of an option is a usage error (click's ``BadParameter``: exit status 2 and the
command's usage line), like an unknown option; a bad *input file* is a :class:`MocanetError`
(exit status 1).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click

F = TypeVar("F", bound=Callable[..., Any])

PRESETS = ("blender", "unity", "unreal", "godot")
MODEL_HELP = "A .safetensors model from 'mocanet-anim train' [default: the packaged model]."
PREVIEW_HELP = (
    "Also write an mp4: the input with its 2D skeleton beside the 3D result from the camera and from the side."
)


class Seconds(click.ParamType):
    """A non-negative, finite number of seconds."""

    name = "seconds"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> float:
        try:
            x = float(value)
        except (TypeError, ValueError):
            self.fail(f"'{value}' is not a number of seconds", param, ctx)
        if not math.isfinite(x) or x < 0:
            self.fail("must be a non-negative number of seconds", param, ctx)
        return x


class Positive(click.ParamType):
    """A positive, finite number (float or int)."""

    def __init__(self, kind: type = float, what: str = "number", maximum: float | None = None) -> None:
        self.kind = kind
        self.name = what
        self.maximum = maximum

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        try:
            x = self.kind(value)
        except (TypeError, ValueError):
            self.fail(f"'{value}' is not a {self.name}", param, ctx)
        if not math.isfinite(x) or x <= 0:
            self.fail(f"must be a positive {self.name}, got {value}", param, ctx)
        if self.maximum is not None and x > self.maximum:
            self.fail(f"must be at most {self.maximum:g}, got {value}", param, ctx)
        return x


class Person(click.ParamType):
    """``--person``: a person number (1, 2, ...), ``largest``, or (where one file per person is written) ``all``."""

    name = "person"

    def __init__(self, allow_all: bool = True) -> None:
        self.allow_all = allow_all

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> str | int:
        text = str(value).strip().lower()
        if text == "largest" or (self.allow_all and text == "all"):
            return text
        if text.isdigit() and int(text) >= 1:
            return int(text)
        if text == "all":
            self.fail(
                "all: export animates one person per output; give a number or 'largest' "
                "(extract --person all writes every person's track, and export takes each)",
                param,
                ctx,
            )
        self.fail(
            f"{value}: give a person number (1, 2, ...), 'largest'" + (" or 'all'" if self.allow_all else ""),
            param,
            ctx,
        )


SECONDS = Seconds()
PERSON = Person()
FPS = Positive(float, "frame rate", maximum=1000.0)  # mocanet_anim.timeseries.MAX_FPS
COUNT = Positive(int, "whole number")
PATH = click.Path(path_type=Path)


def stack(*decorators: Callable[[F], F]) -> Callable[[F], F]:
    def apply(f: F) -> F:
        for d in reversed(decorators):
            f = d(f)
        return f

    return apply


def rig_options(required: bool) -> Callable[[F], F]:
    """``--rig``, ``--map`` and ``--embed``: the target rig or character file."""
    return stack(
        click.option(
            "--rig",
            "rig_name",
            required=required,
            default=None,
            help="Target rig: a built-in name (see 'mocanet-anim rigs'), a rig TOML path, or a character file (.glb/.gltf/.usd*/.fbx/.bvh).",
        ),
        click.option(
            "--map",
            "map_file",
            default=None,
            type=PATH,
            help="Bone mapping TOML (from 'mocanet-anim rig inspect FILE -o'): maps a character --rig's bones; "
            "for convert with a built-in --rig, the mocap source's.",
        ),
        click.option(
            "--embed",
            is_flag=True,
            help="With a glTF character: write a copy of it with the new animation added; with a USD character: an animation layer to sublayer onto it.",
        ),
    )


def file_options(preset_help: str = "") -> Callable[[F], F]:
    """``--no-mesh`` and ``--preset``: what the written file holds and whose conventions it follows."""
    return stack(
        click.option(
            "--no-mesh", is_flag=True, help="glTF/USD: write the skeleton and animation only, without a body mesh."
        ),
        click.option(
            "--preset",
            type=click.Choice(PRESETS),
            default=None,
            help="Engine conventions: units and up axis where the format has them, and a ground-level 'root' bone "
            "carrying the root motion for unity, unreal and godot" + preset_help + ".",
        ),
    )


def span_options(what: str = "the input") -> Callable[[F], F]:
    """``--start`` and ``--end`` in seconds."""
    return stack(
        click.option("--start", type=SECONDS, default=None, help=f"First second of {what} to use."),
        click.option("--end", type=SECONDS, default=None, help=f"Second of {what} to stop at."),
    )


def model_option() -> Callable[[F], F]:
    """``--model``: a model file instead of the packaged one."""
    return click.option("--model", "model_path", type=PATH, default=None, help=MODEL_HELP)


def json_option(help: str = "JSON results on stdout and JSON progress lines on stderr.") -> Callable[[F], F]:
    """``--json``."""
    return click.option("--json", "as_json", is_flag=True, help=help)


def check_span(start: float | None, end: float | None) -> None:
    """``--end`` after ``--start`` (a usage error otherwise)."""
    if start is not None and end is not None and end <= start:
        raise click.BadParameter(f"--end ({end:g} s) must be after --start ({start:g} s)", param_hint="'--end'")


def workers_option() -> Callable[[F], F]:
    """``--workers N``: processes that decode and pose chunks of a video side by side."""
    return click.option(
        "--workers",
        type=click.IntRange(min=1),
        default=None,
        help="Processes that decode and pose chunks of the video side by side [default: the usable cores].",
    )
