"""Which law a configuration names: the built-in ones, and laws users write in files or modules.

``[controller] law = ...`` takes

- a built-in law's name (:data:`LAWS`);
- ``"my_law.py:MyLaw"``: class ``MyLaw`` of a Python file, relative to the config file's folder
  (stored with its absolute path, so that a study's workers find it too);
- ``"package.module:MyLaw"``: class ``MyLaw`` of an importable module.

A user's file is imported only from the path its config names.  Every law is checked once on
loading (:func:`flexdesign.controllers.base.check_law`); anything wrong -- a syntax error, a
missing class or method, wrong dimensions, a non-finite default, a parameter without a unit, a name
of the law interface (an input), equations that differ between two traces -- raises
:class:`~flexdesign.controllers.base.LawError` naming the file, the law and the problem.  A name
of the loop's tables (a plant state, a shaper's impulse) is refused when the law enters a loop
(:func:`flexdesign.closedloop.loop_law`).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import re
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from ..cache import LruCache
from ..errors import ParameterError
from ..schema import check_value, did_you_mean
from .adaptive import VARIANTS, AdaptiveLaw
from .base import Law, LawError, check_law
from .lqg import LqgLaw
from .open_loop import OpenLoopLaw
from .pd_strain import PdStrainLaw

__all__ = ["LAWS", "BUILT_IN_ESTIMATES", "resolve_spec", "get_law", "law_table_values", "law_for",
           "law_config"]

#: The built-in laws by name.
LAWS: dict[str, Callable[[], Law]] = {
    **{name: (lambda n=name: AdaptiveLaw(n)) for name in VARIANTS},
    "pd_strain": PdStrainLaw,
    "lqg": LqgLaw,
    "open_loop": OpenLoopLaw,
}


def _union(*tables: tuple[tuple[str, str], ...]) -> tuple[tuple[str, str], ...]:
    out: dict[str, tuple[str, str]] = {}
    for table in tables:
        for name, unit in table:
            out.setdefault(name, (name, unit))
    return tuple(out.values())


#: The estimates the built-in laws report (:attr:`Law.reported_estimates`), in order: what a table
#: that has the same columns whatever law it runs holds (the batch's ``<name>_hat_final``).
BUILT_IN_ESTIMATES: tuple[tuple[str, str], ...] = _union(
    AdaptiveLaw.reported_estimates, PdStrainLaw.reported_estimates, LqgLaw.reported_estimates)

_MODULE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
_CLASS = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_LAWS: LruCache[Law] = LruCache(
    "controllers.loader.laws", maxsize=32,
    holds="a law loaded and checked, by _law_key (its spec, and its file's mtime and size)")


def _bad(spec: Any, why: str) -> ParameterError:
    return ParameterError(f"controller.law: {spec!r} {why}")


def resolve_spec(spec: Any, base_dir: str | Path | None = None) -> str:
    """The normalised form of a law spec: a built-in name, ``"/abs/file.py:Class"`` or
    ``"package.module:Class"``.  Raises ParameterError for a malformed spec (the file itself is
    read by :func:`get_law`)."""
    if not isinstance(spec, str):
        raise ParameterError(f"controller.law: expected a law name or 'file.py:Class', got "
                             f"{type(spec).__name__}")
    if spec in LAWS:
        return spec
    target, sep, cls = spec.rpartition(":")
    if not sep:
        raise _bad(spec, f"is not a built-in law (built-in: {', '.join(LAWS)}) nor "
                         f"'file.py:Class' or 'package.module:Class'{did_you_mean(spec, LAWS)}")
    if not _CLASS.match(cls):
        raise _bad(spec, f"names the class {cls!r}, which is not a valid class name")
    if target.endswith(".py"):
        path = Path(target).expanduser()
        if not path.is_absolute():
            path = Path(base_dir or Path.cwd()) / path
        return f"{path.resolve()}:{cls}"
    if not _MODULE.match(target):
        raise _bad(spec, f"names {target!r}, which is neither a .py file nor a module path")
    return f"{target}:{cls}"


def _load_class(spec: str) -> tuple[type, str]:
    target, _, cls = spec.rpartition(":")
    if target.endswith(".py"):
        path = Path(target)
        source = str(path)
        try:
            code = path.read_bytes()
        except OSError as exc:
            raise LawError(f"{source}: cannot read the law file ({exc.strerror})") from None
        name = "flexdesign_law_" + hashlib.sha256(source.encode() + code).hexdigest()[:16]
        module = sys.modules.get(name)
        if module is None:
            try:
                compiled = compile(code, source, "exec")
            except SyntaxError as exc:
                raise LawError(f"{source}: syntax error in line {exc.lineno}: {exc.msg}") from None
            module_spec = importlib.util.spec_from_loader(name, loader=None, origin=source)
            module = importlib.util.module_from_spec(module_spec)
            module.__file__ = source
            sys.modules[name] = module
            try:
                exec(compiled, module.__dict__)  # noqa: S102 - the file the user's config names
            except Exception as exc:  # noqa: BLE001 - a user's code: report what it raised
                del sys.modules[name]
                raise LawError(f"{source}: importing the law file raised "
                               f"{type(exc).__name__}: {exc}") from None
    else:
        source = target
        try:
            module = importlib.import_module(target)
        except Exception as exc:  # noqa: BLE001 - a user's module: report what it raised
            raise LawError(f"{target}: cannot import the law's module ({type(exc).__name__}: "
                           f"{exc})") from None
    obj = getattr(module, cls, None)
    if obj is None:
        found = sorted(n for n, v in vars(module).items() if isinstance(v, type)
                       and issubclass(v, Law) and v is not Law)
        raise LawError(f"{source}: has no class {cls!r}"
                       + (f" (laws in it: {', '.join(found)})" if found else ""))
    if not isinstance(obj, type) or not issubclass(obj, Law):
        raise LawError(f"{source}: {cls} is not a class derived from flexdesign.controllers.Law")
    return obj, source


def get_law(spec: str) -> Law:
    """The law a normalised spec names (loaded and checked once per process and file content).

    Raises
    ------
    LawError
        The file or module cannot be loaded, or the law fails :func:`check_law`.
    """
    def build() -> Law:
        if spec in LAWS:
            law, source = LAWS[spec](), ""
        else:
            cls, source = _load_class(spec)
            try:
                law = cls()
            except Exception as exc:  # noqa: BLE001 - a user's code: report what it raised
                raise LawError(f"{source}: creating {cls.__name__}() raised "
                               f"{type(exc).__name__}: {exc}") from None
        check_law(law, source=source)
        return law
    return _LAWS.get(_law_key(spec), build)


def _law_key(spec: str) -> tuple:
    """What fixes the law of a normalised spec: the spec, and for a file its modification time
    and size (an edited file is loaded again)."""
    if spec in LAWS:
        return (spec,)
    target = spec.rpartition(":")[0]
    try:
        stat = Path(target).stat() if target.endswith(".py") else None
    except OSError:
        stat = None
    return (spec, stat and stat.st_mtime_ns, stat and stat.st_size)


def _flatten(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, Mapping):
            out |= _flatten(value, f"{prefix}{key}.")
        else:
            out[f"{prefix}{key}"] = value
    return out


def _check_shape(values: Mapping[str, Any], keys: list[str], prefix: str) -> None:
    """A table where the law has a value, or a value where it has a table, named like the
    rest of the config's errors."""
    for key, value in values.items():
        path = f"{prefix}{key}"
        is_table = any(k.startswith(path + ".") for k in keys)
        if isinstance(value, Mapping):
            if path in keys:
                raise ParameterError(f"controller.{path}: expected a value, got a table")
            _check_shape(value, keys, path + ".")
        elif is_table:
            raise ParameterError(f"controller.{path}: expected a table, got "
                                 f"{type(value).__name__}")


def _designed_keys(law: Law) -> set[str]:
    """The designed keys of a law at its default structure (for the hint of an unknown key)."""
    config = {p.key: p.default for p in law.parameters}
    try:
        table = law.parameter_table(config)
    except Exception:  # noqa: BLE001 - only a hint: fall back to the declared table
        table = law.parameters
    return {p.key for p in table if p.designed}


def law_table_values(spec: str, values: Mapping[str, Any]) -> tuple[tuple[str, Any], ...]:
    """Every config key of the law with its value (given or default), validated, in the order
    of the law's table.  ``values`` is nested like the TOML document."""
    law = get_law(spec)
    table = [p for p in law.parameters if not p.designed]
    keys = [p.key for p in table]
    _check_shape(values, keys, "")
    for key in _flatten(values):
        if key not in keys:
            why = " (computed by the law's design step)" if key in _designed_keys(law) else \
                did_you_mean(key, keys)
            raise ParameterError(f"controller.{key}: unknown key{why} (law {law.name!r})")
    flat = _flatten(values)
    return tuple((p.key, check_value("controller", p.key, p.info, flat.get(p.key, p.default)))
                 for p in table)


def law_for(params: Any, controller: str | None = None) -> Law:
    """The law of a parameter set, or the law ``controller`` names when it reads the same keys
    (the paper's law and its baselines share one table).

    Raises
    ------
    ParameterError
        ``controller`` names a law with other keys than the configured one.
    """
    configured = get_law(params.controller.law)
    if controller is None or controller == params.controller.law:
        return configured
    if not isinstance(controller, str) or (controller not in LAWS and ":" not in controller):
        raise ParameterError(f"controller: {controller!r} is not one of {', '.join(LAWS)} "
                             "(or a 'file.py:Class' / 'package.module:Class' law)")
    other = get_law(resolve_spec(controller))
    if not other.same_table(configured):
        raise ParameterError(f"controller: law {controller!r} reads other [controller] keys than "
                             f"the configured law {params.controller.law!r}; set "
                             f"[controller] law = {controller!r} in the config instead")
    return other


def law_config(params: Any) -> dict[str, Any]:
    """The configured values of the law's keys, by key (``"Gamma.J_h"``)."""
    return dict(params.controller.values)
