"""Command-line options built from configuration dataclasses (see
:func:`valuewalk.core.options.option`).

Each field with CLI metadata becomes one option whose default and help come from the field, so
the library's and the command line's defaults cannot drift apart. Values land in
``args.<Class>.<field>`` and :func:`config_from_args` builds the dataclass back.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
from typing import Any

__all__ = ["FLAGS", "flag_of", "add_options", "config_from_args", "option_value", "name_flags",
           "for_command_line", "add_sampler_options", "sampler_settings_from_args"]


# The command line's names for the configuration fields whose flag is not ``--field-name``
# (``ClassName.field`` -> flag; a boolean that defaults to True is switched off by its flag).
# Command-line metadata, kept here rather than in the library's configs.
FLAGS = {
    "ChainConfig.num_chains": "--chains",
    "ChainConfig.num_warmup": "--warmup",
    "ChainConfig.num_samples": "--samples",
    "ChainConfig.progress": "--no-progress",
    "ActiveConfig.warm_start": "--fresh-rounds",
    "NUTSConfig.dense_mass": "--mass",
    "NUTSConfig.target_acceptance_rate": "--target-acceptance",
    "MAMSConfig.target_acceptance_rate": "--mams-acceptance",
    "MAMSConfig.target_num_integration_steps": "--mams-steps",
    "MCLMCConfig.desired_energy_variance": "--mclmc-energy-variance",
    "DHMCConfig.path_length": "--dhmc-path-length",
    "DHMCConfig.target_acceptance_rate": "--dhmc-acceptance",
    "ModelConfig.reward_type": "--reward",
    "ModelConfig.rationality": "--alpha",
    "ValueWalkConfig.jacobian": "--no-jacobian",
    "PolicyWalkConfig.num_steps": "--pw-steps",
    "PolicyWalkConfig.thin": "--pw-thin",
    "PolicyWalkConfig.burn_in": "--pw-burn-in",
    "PolicyWalkConfig.step": "--pw-step",
    "PolicyWalkConfig.proposal": "--pw-proposal",
    "AvrilConfig.num_steps": "--avril-steps",
    "AvrilConfig.learning_rate": "--avril-learning-rate",
    "AvrilConfig.td_weight": "--avril-td-weight",
    "GridworldConfig.out_dir": "--out",
    "GridworldConfig.num_pairs": "--pairs",
    "ActiveConfig.rationality": "--alpha",
    "ModelChoice.rationality": "--alpha",
    "JobConfig.env_id": "--env",
    "JobConfig.demos_path": "--demos",
    "JobConfig.out_dir": "--out",
    "JobConfig.progress": "--no-progress",
    "NavigationConfig.out_dir": "--out",
    "NavigationConfig.progress": "--no-progress",
}


def flag_of(cls, name: str) -> str:
    """The command-line flag of field ``name`` of the config class ``cls``."""
    return FLAGS.get(f"{cls.__name__}.{name}", "--" + name.replace("_", "-"))


def _dest(cls, name: str) -> str:
    return f"{cls.__name__}.{name}"


def _value_type(field: dataclasses.Field):
    annotation = str(field.type)
    if "int" in annotation and "float" not in annotation:
        return int
    if "float" in annotation:
        return float
    return str


def for_command_line(message: str, field: str | tuple[str, ...] | None,
                     flags: dict[str, str]) -> str:
    """A library message with the configuration fields it names shown as their flags, from
    ``flags`` (field name -> flag: the ``field_flags`` of the command that ran): ``field`` (one
    name or several; one-word names too) and every name with an underscore that is an
    option's."""
    fields = (field,) if isinstance(field, str) else field or ()
    names = {name for name in flags if "_" in name} | {name for name in fields if name in flags}
    for name in sorted(names, key=len, reverse=True):
        message = re.sub(rf"(?<![\w-]){re.escape(name)}(?![\w-])", flags[name], message)
    return message


def name_flags(parser, **flags: str) -> None:
    """Record, in ``parser``'s ``field_flags`` default, the flags of its options under the
    names library messages use for them (a command's own field names, as
    :func:`add_options` records them, or e.g. ``num_trajectories="--trajectories"``)."""
    known = dict(parser.get_default("field_flags") or {})
    for name, flag in flags.items():
        known.setdefault(name, flag)
    parser.set_defaults(field_flags=known)


def add_options(parser, cls, title: str | None = None, *, defaults: dict | None = None,
                required: tuple[str, ...] = (), exclude: tuple[str, ...] = (),
                help_overrides: dict | None = None) -> None:
    """Add an option per CLI field of the dataclass ``cls`` to ``parser`` (in a group ``title``).

    ``defaults`` overrides a field's default for this command (e.g. its chain budget),
    ``required`` names fields without a default here, ``exclude`` fields this command omits.
    """
    group = parser.add_argument_group(title) if title else parser
    for field in dataclasses.fields(cls):
        meta = field.metadata
        if "help" not in meta or not meta["cli"] or field.name in exclude:
            continue
        default = (defaults or {}).get(field.name, field.default)
        flag = flag_of(cls, field.name)
        name_flags(parser, **{field.name: flag})
        help_text = (help_overrides or {}).get(field.name, meta["help"])
        if default is not field.default:  # this command's own default replaces the field's
            help_text = re.sub(r" \(default: [^)]*\)$", "", help_text)
        help_text = help_text.replace("%", "%%")  # argparse formats help with %
        dest = _dest(cls, field.name)
        choices = meta["choices"]
        if callable(choices):  # a registry's names, read when the parser is built
            choices = tuple(choices())
        if isinstance(default, bool) and not isinstance(choices, dict):
            action = "store_false" if default else "store_true"
            group.add_argument(flag, dest=dest, action=action, default=default, help=help_text)
            continue
        kwargs: dict[str, Any] = {"dest": dest, "help": help_text}
        if isinstance(choices, dict):
            words = {value: word for word, value in choices.items()}
            kwargs.update(choices=list(choices), default=words[default])
            shown = words[default]
        else:
            kwargs.update(type=_value_type(field), default=default)
            if choices:
                kwargs["choices"] = choices
            else:
                kwargs["metavar"] = flag.lstrip("-").replace("-", "_").upper()
            shown = default
        if field.name in required:
            kwargs["required"] = True
            kwargs.pop("default")
        elif shown is not None and "(default" not in help_text:
            kwargs["help"] = f"{help_text} (default: {shown:g})" if isinstance(
                shown, float) else f"{help_text} (default: {shown})"
        group.add_argument(flag, **kwargs)


def config_from_args(cls, args: argparse.Namespace, **fixed):
    """Build ``cls`` from the options :func:`add_options` added, plus ``fixed`` fields."""
    values = {}
    for field in dataclasses.fields(cls):
        dest = _dest(cls, field.name)
        if field.name in fixed or not hasattr(args, dest):
            continue
        value = getattr(args, dest)
        choices = field.metadata.get("choices")
        if isinstance(choices, dict):
            value = choices[value]
        values[field.name] = value
    return cls(**values, **fixed)


def add_sampler_options(parser, title: str) -> None:
    """The options of every sampler in :data:`valuewalk.core.kernels.KERNELS` (each in a group
    ``"{title} {name} (--sampler {name})"``): the table the command line reads, so a sampler
    registered before the parser is built has its options here with no other edit."""
    from valuewalk.core.kernels import KERNELS

    for name, config_class in KERNELS.items():
        add_options(parser, config_class, f"{title} {name} (--sampler {name})")


def sampler_settings_from_args(args: argparse.Namespace, name: str):
    """The settings of the registered sampler ``name`` from the options
    :func:`add_sampler_options` added."""
    from valuewalk.core.kernels import KERNELS, sampler_config

    sampler_config(name)  # refuses an unknown name with the list of known ones
    return config_from_args(KERNELS[name], args)


def option_value(cls, args: argparse.Namespace, name: str):
    """The parsed value of field ``name`` of ``cls``."""
    return getattr(args, _dest(cls, name))
