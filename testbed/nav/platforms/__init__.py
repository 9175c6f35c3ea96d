"""Calculated platforms and estimators, one control law per module (see :mod:`.base`).

``schuler`` (P0, undamped), ``self_damped`` (P1, acceleration-damped with the appendix-C
adaptive smoothing), ``gnss_damped`` (P2, third-order GNSS-velocity damping), ``ekf``
(conventional loosely coupled error-state Kalman filter), ``scalar`` (appendix B scalar
adaptive estimation).
"""

from __future__ import annotations

import importlib
import inspect

from testbed.errors import InputError, did_you_mean, format_problem

_CLASSES = {"schuler": ("schuler", "SchulerPlatform"),
            "self_damped": ("self_damped", "SelfDampedPlatform"),
            "gnss_damped": ("gnss_damped", "GnssDampedPlatform"),
            "ekf": ("ekf", "EkfPlatform"),
            "scalar": ("scalar", "ScalarPlatform"),
            # tightly coupled: runs only where satellite observations are given (not a default)
            "ekf_tc": ("ekf_tc", "EkfTcPlatform")}

#: the platforms a run has by default, in the order every table and file lists them (the
#: master comes after: scoring.SCORE_PLATFORMS; a new one goes at the end, the stream's
#: system ids follow this order)
PLATFORM_NAMES = tuple(name for name in _CLASSES if name != "ekf_tc")


def platform_class(name: str):
    """The class implementing platform ``name``."""
    try:
        mod, cls = _CLASSES[name]
    except KeyError:
        raise ValueError(f"platform '{name}' unknown (allowed: {', '.join(_CLASSES)})") from None
    return getattr(importlib.import_module(f"{__name__}.{mod}"), cls)


def platform_keywords(name: str) -> tuple[str, ...]:
    """The keyword parameters of platform ``name``'s constructor, in its order: its own and,
    where it passes further keywords on (``**kw``; a wrapper ``(*a, **k)`` too), its base
    classes'."""
    out: list[str] = []
    for cls in platform_class(name).__mro__:
        init = cls.__dict__.get("__init__")
        if init is None:
            continue
        params = list(inspect.signature(init).parameters.values())
        # after self, init, t_s, ctx (or a *args that takes them), and the keyword-only ones
        own = ([p for p in params if p.kind == p.POSITIONAL_OR_KEYWORD][4:]
               + [p for p in params if p.kind == p.KEYWORD_ONLY])
        out += [p.name for p in own if p.name not in out]
        if not any(p.kind == p.VAR_KEYWORD for p in params):
            break
    return tuple(out)


def check_params(params: dict, source: str = "NavConfig.params") -> None:
    """Raise :class:`~testbed.errors.InputError` naming every platform ``params`` {name:
    {keyword: value}} does not know, and every keyword its platform does not take, with the
    allowed ones (the constructors would raise a bare TypeError for the first, after the
    alignment)."""
    problems = []
    for name, kw in params.items():
        if name not in _CLASSES:
            problems.append(format_problem(source, name, "unknown platform" + did_you_mean(name, _CLASSES),
                                           list(_CLASSES)))
            continue
        allowed = platform_keywords(name)
        for k in kw:
            if k not in allowed:
                problems.append(format_problem(source, f"{name}.{k}",
                                               "unknown keyword" + did_you_mean(k, allowed),
                                               allowed or "none: it takes no keywords"))
    if problems:
        raise InputError(problems)


def make_platform(name: str, init, t_s, ctx, **params):
    """An instance of platform ``name`` started at ``init`` (keyword ``params`` override its
    defaults; an unknown keyword is an InputError naming it and the allowed ones)."""
    check_params({name: params})
    return platform_class(name)(init, t_s, ctx, **params)
