"""Effects written by the user: a torque or a voltage as a plain function, compiled into the kernel's hooks.

::

    from labkit.motor.effects import Param, torque_effect, voltage_effect

    @torque_effect("fan", params=[Param("c", "N m s^2/rad^2", 1e-4, (0.0, 1e-2), (0.0, 5e-4), "drag coefficient")],
                   summary="a fan on the shaft")
    def fan(omega, theta, i, u, t, c):
        return -c * omega * abs(omega)      # extra torque on the output shaft [N m]

The function takes the five signals at the start of each internal step -- ``omega`` [rad/s],
``theta`` [rad], ``i`` [A], ``u`` [V] (the command as the driver passes it on) and ``t`` [s] --
then one argument per :class:`~labkit.motor.effects.base.Param`, in order. A ``torque_effect``
returns a torque on the output shaft [N m] (positive in the positive direction), added to Eq. (5)
and held over the step like the kernel's other external torques; a ``voltage_effect`` returns the
voltage that reaches the winding [V] (Eq. 1) from ``u``, held over the step like the command.

The decorator checks the function (its signature, a grid of states it must return a finite number
for, that numba compiles it and computes what Python computes), makes an
:class:`~labkit.motor.effects.base.Effect` class of it (registered under ``name``: fitted, searched
and simulated like a built-in effect) and returns that class. Every problem is one
:class:`~labkit.errors.EffectError` that names the effect, its file and line, and says how to fix it.
In the kernel (:mod:`labkit.motor.kernel`) the user functions of a model are called through one
compiled hook per kind (a numba ``cfunc``); at most :data:`~labkit.motor.kernel.N_HOOK_PARAMS`
parameters per kind and model. A simulation that turns non-finite is reported with the effect and
the state where it did (:func:`check_outputs`).

:func:`load_effects` runs a file of such effects (``labkit diagnose FILE --effects my_effects.py``):
it is the user's own code, run by the user on their own machine; nothing in labkit's grading loads one.
"""

from __future__ import annotations

import dis
import inspect
import itertools
import math
import os
import sys
import types
from pathlib import Path
from typing import Callable, ClassVar

import numpy as np

from labkit.errors import EffectError, LabkitError
from labkit.motor import kernel
from labkit.motor.effects.base import REGISTRY, Effect, Param, register

#: The signals every user function takes first, in this order.
SIGNALS = ("omega", "theta", "i", "u", "t")
#: States at which a new effect's function must return a finite number (the check before compiling).
_PROBE = {"omega": (-30.0, -3.0, -0.2, 0.0, 0.2, 3.0, 30.0), "theta": (-7.0, 0.0, 1.0, 20.0),
          "i": (-1.5, 0.0, 1.5), "u": (-12.0, 0.0, 12.0), "t": (0.0, 1.0, 10.0)}
#: Names a user effect may not take (the built-in effects stay as they are).
_BUILTIN = frozenset(REGISTRY)
#: Base-model parameter names (flat parameter tables put them beside the effects').
_BASE_NAMES = frozenset(("Ra", "La", "Ks", "J", "B", "Tc", "gear_ratio", "counts_per_rev", "v_supply"))


class UserEffect(Effect):
    """An effect made by :func:`torque_effect` or :func:`voltage_effect` (see the module docstring)."""

    #: ``"torque"`` or ``"voltage"``
    kind: ClassVar[str] = ""
    #: the user's function (Python) and the same compiled by numba
    function: ClassVar[Callable] = None
    compiled: ClassVar[Callable] = None
    #: where it was defined: ``"my_effects.py, line 4"``
    where: ClassVar[str] = ""
    #: starting points tried (one simulation each) before the fit (labkit.fitting.add_effect): the whole grid of
    #: three parameters (27), as a user's parameters may be edges or switching times whose cost has flat parts
    start_budget: ClassVar[int] = 27

    def apply(self, coef) -> None:
        entry = (type(self), tuple(self.values[p.name] for p in self.parameters))
        if self.kind == "torque":
            coef.user_torque = tuple(coef.user_torque) + (entry,)
        else:
            coef.user_voltage = tuple(coef.user_voltage) + (entry,)

    @classmethod
    def describe(cls) -> str:
        """The effect in one line: name, kind, parameters and where it was written."""
        ps = ", ".join(f"{p.name} [{p.unit}]" for p in cls.parameters) or "no parameters"
        return f"{cls.name} (user {cls.kind} effect, {ps}; {cls.where})"


def torque_effect(name: str, params=(), summary: str = "", doc: str | None = None):
    """Decorator: ``fn(omega, theta, i, u, t, *params) -> torque [N m]`` as an effect named ``name``."""
    return _decorator("torque", name, params, summary, doc)


def voltage_effect(name: str, params=(), summary: str = "", doc: str | None = None):
    """Decorator: ``fn(omega, theta, i, u, t, *params) -> voltage [V]`` reaching the winding from ``u``."""
    return _decorator("voltage", name, params, summary, doc)


def _decorator(kind, name, params, summary, doc):
    def make(fn):
        return make_effect(kind, name, fn, params, summary=summary, doc=doc)
    return make


def _where(fn) -> str:
    code = getattr(fn, "__code__", None)
    if code is None:
        return "unknown file"
    return f"{Path(code.co_filename).name}, line {code.co_firstlineno}"


def make_effect(kind: str, name: str, fn: Callable, params=(), *, summary: str = "", doc: str | None = None,
                register_it: bool = True):
    """The effect class for the user's function ``fn`` (what the decorators return); see the module docstring.

    ``register_it`` False keeps it out of :data:`~labkit.motor.effects.base.REGISTRY` (so no search tries it):
    physics labkit simulates but does not offer (``labkit mystery --outside``, :mod:`labkit.discovery.outside`).

    Raises
    ------
    EffectError
        A bad name, parameter list or signature; the function raises or returns something that is not a
        finite number on the probe states; numba cannot compile it, or computes something else.
    """
    where = _where(fn)
    label = f"effect {name!r} ({where})"
    if kind not in ("torque", "voltage"):
        raise EffectError(f"{label}: kind must be 'torque' or 'voltage', got {kind!r}.")
    if not isinstance(name, str) or not name.isidentifier():
        raise EffectError(f"effect name {name!r} ({where}) must be a word such as 'fan' or 'brake' "
                          "(letters, digits, underscores).")
    if name in _BUILTIN and register_it:
        raise EffectError(f"{label}: {name!r} is a built-in effect of labkit; give yours another name.")
    if not callable(fn) or not hasattr(fn, "__code__"):
        raise EffectError(f"{label}: decorate a plain function (def ...), got {fn!r:.60}.")
    params = _check_params(label, params)
    _check_signature(label, fn, params)
    _probe(label, kind, fn, params)
    compiled = _compile(label, fn, params)
    body = {
        "name": name, "summary": summary or f"user {kind} effect {fn.__name__}", "parameters": params,
        "kind": kind, "function": staticmethod(fn), "compiled": staticmethod(compiled), "where": where,
        "uses_angle": "theta" in _loaded_names(fn),
        "__doc__": doc or inspect.getdoc(fn) or f"User {kind} effect {name!r} ({where}).",
        "__module__": getattr(fn, "__module__", __name__),
    }
    cls = type(f"UserEffect_{name}", (UserEffect,), body)
    if register_it:
        _replace_user(name, params, label)
        register(cls)
        _LOADED.append(name)
    return cls


def _check_params(label: str, params) -> tuple[Param, ...]:
    if isinstance(params, Param):
        params = [params]
    try:
        params = tuple(params)
    except TypeError:
        raise EffectError(f"{label}: params must be a list of Param(...), got {params!r:.80}.") from None
    seen = set()
    for p in params:
        if not isinstance(p, Param):
            raise EffectError(f"{label}: params must be Param(name, unit, default, bounds, typical, doc) objects, "
                              f"got {p!r:.80}.")
        if not isinstance(p.name, str) or not p.name.isidentifier():
            raise EffectError(f"{label}: parameter name {p.name!r} must be a word such as 'c' or 'T_brake'.")
        if p.name in SIGNALS or p.name in _BASE_NAMES:
            raise EffectError(f"{label}: parameter {p.name!r} has the name of a signal or a base-model parameter; "
                              "rename it (e.g. 'k_' + name).")
        if p.name in seen:
            raise EffectError(f"{label}: parameter {p.name!r} appears twice; give each parameter its own name.")
        seen.add(p.name)
        try:
            lo, hi = (float(x) for x in p.bounds)
            tlo, thi = (float(x) for x in p.typical)
            default = float(p.default)
        except (TypeError, ValueError):
            raise EffectError(f"{label}: parameter {p.name!r} needs numbers: default, bounds (lo, hi) and typical "
                              f"(lo, hi); got default {p.default!r}, bounds {p.bounds!r}, typical {p.typical!r}.") \
                from None
        if not all(math.isfinite(x) for x in (lo, hi, tlo, thi, default)) or not lo <= tlo <= thi <= hi:
            raise EffectError(f"{label}: parameter {p.name!r} needs finite bounds that hold its typical range: "
                              f"lo <= typical lo <= typical hi <= hi, got bounds {p.bounds!r}, typical {p.typical!r}.")
        if not lo <= default <= hi:
            raise EffectError(f"{label}: parameter {p.name!r} has default {p.default!r} outside its bounds "
                              f"{p.bounds!r}.")
        if not isinstance(p.unit, str) or not p.unit.strip():
            raise EffectError(f"{label}: parameter {p.name!r} needs its unit, e.g. 'N m' or 'rad/s'.")
    if len(params) > kernel.N_HOOK_PARAMS:
        raise EffectError(f"{label}: {len(params)} parameters; an effect takes at most {kernel.N_HOOK_PARAMS}.")
    return params


def _check_signature(label: str, fn, params) -> None:
    want = SIGNALS + tuple(p.name for p in params)
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        raise EffectError(f"{label}: cannot read the function's arguments; write it as a plain def.") from None
    got = tuple(sig.parameters)
    plain = all(a.kind is inspect.Parameter.POSITIONAL_OR_KEYWORD for a in sig.parameters.values())
    if got != want or not plain:
        shown = ", ".join(str(a) for a in sig.parameters.values())
        raise EffectError(f"{label}: {fn.__name__}({shown}) has the wrong arguments; write "
                          f"def {fn.__name__}({', '.join(want)}): the five signals, then one argument per Param "
                          "of params=[...], in that order.")


def _states(params):
    sets = [tuple(p.default for p in params), tuple(p.typical[0] for p in params),
            tuple(p.typical[1] for p in params)]
    grid = itertools.product(*(_PROBE[s] for s in SIGNALS))
    for state in grid:
        for ps in dict.fromkeys(sets):
            yield state + ps


def _call_text(fn, args) -> str:
    names = SIGNALS + tuple(inspect.signature(fn).parameters)[len(SIGNALS):]
    return f"{fn.__name__}(" + ", ".join(f"{n}={a:.4g}" for n, a in zip(names, args)) + ")"


def _probe(label: str, kind: str, fn, params) -> None:
    unit = "N m" if kind == "torque" else "V"
    for args in _states(params):
        try:
            r = fn(*args)
        except Exception as exc:  # the user's code: any exception is theirs to fix
            raise EffectError(f"{label}: {_call_text(fn, args)} raised {type(exc).__name__}: {exc}; it must return "
                              f"a {kind} [{unit}] for any state.") from None
        if isinstance(r, (bool, np.bool_)) or not isinstance(r, (int, float, np.integer, np.floating)):
            raise EffectError(f"{label}: {_call_text(fn, args)} returned {r!r:.60}; it must return the {kind} "
                              f"[{unit}] as one number (did the function forget 'return'?).")
        if not math.isfinite(float(r)):
            raise EffectError(f"{label}: {_call_text(fn, args)} returned {float(r)!r}; it must return a finite "
                              f"{kind} [{unit}] for any state (guard divisions and logarithms).")


def _jit_disabled() -> bool:
    try:
        from numba.core import config
    except ImportError:  # pragma: no cover - exercised only without numba
        return True
    return bool(config.DISABLE_JIT)


def _compile(label: str, fn, params):
    """``fn`` compiled by numba (or ``fn`` itself when numba's JIT is off), checked against Python."""
    if _jit_disabled():
        return fn
    from numba import njit
    from numba.core.errors import NumbaError

    jf = njit(error_model="numpy")(fn)
    samples = list(itertools.islice(_states(params), 0, None, 41))
    try:
        for args in samples:
            a, b = float(jf(*[float(x) for x in args])), float(fn(*args))
            if not math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12):
                raise EffectError(f"{label}: compiled, {_call_text(fn, args)} gives {a!r} but Python gives {b!r}; "
                                  "use float arithmetic (2.0, not 2; no integer division) and scalar functions.")
    except NumbaError as exc:
        first = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), str(exc))
        raise EffectError(f"{label}: numba cannot compile {fn.__name__}: {first[:200]}; use plain arithmetic on "
                          "the numbers, abs, min, max, math.* and numpy scalar functions (np.sign, np.tanh).") from None
    return jf


def _loaded_names(fn) -> set:
    """The local names the function reads (to see whether it uses the angle)."""
    return {ins.argval for ins in dis.get_instructions(fn) if ins.opname.startswith("LOAD_FAST")}


#: names of the user effects made in this process, in order (the last load's are at the end)
_LOADED: list[str] = []


def _replace_user(name: str, params, label: str) -> None:
    """A user effect of the same name is replaced (a notebook cell run again); a parameter name another
    user effect (or a built-in one) already uses is refused: flat parameter tables keep one value per name."""
    taken = {}
    for n, cls in REGISTRY.items():
        if n == name:
            continue
        for p in cls.parameters:
            taken[p.name] = n
    for p in params:
        if p.name in taken:
            other = taken[p.name]
            kind = "user" if issubclass(REGISTRY[other], UserEffect) else "built-in"
            raise EffectError(f"{label}: parameter {p.name!r} is already a parameter of the {kind} effect {other!r}; "
                              f"give it another name (e.g. {p.name + '_' + name!r}).")
    if name in REGISTRY and issubclass(REGISTRY[name], UserEffect):
        del REGISTRY[name]


def user_effects() -> list[str]:
    """Names of the user effects registered now."""
    return [n for n, cls in REGISTRY.items() if issubclass(cls, UserEffect)]


# ----------------------------------------------------------------------------- the kernel's hooks

_HOOKS: dict[tuple, tuple] = {}


def compiled_hooks(torque: tuple, voltage: tuple) -> tuple:
    """``(torque_hook, voltage_hook)`` for :func:`labkit.motor.kernel.run_hooked` (``None`` for a kind the
    model has none of): the user effects of each kind (classes, in order) in one function of :data:`~labkit.motor.kernel.HOOK_SIGNATURE` -- torques summed,
    voltages applied in turn -- whose parameters come from the coefficient vector. An exception inside
    gives NaN (found by :func:`check_outputs`). Compiled once per combination."""
    key = (torque, voltage)
    if key not in _HOOKS:
        _HOOKS[key] = (_hook("torque", torque), _hook("voltage", voltage))
    return _HOOKS[key]


def _hook(kind: str, classes: tuple):
    if not classes:
        return None
    jit = not _jit_disabled()
    ns = {"nan": math.nan}
    slots = [f"p{k}" for k in range(kernel.N_HOOK_PARAMS)]
    calls, used = [], 0
    for j, cls in enumerate(classes):
        ns[f"f{j}"] = cls.compiled if jit else cls.function
        args = ", ".join(list(SIGNALS[:3]) + ["u" if kind == "torque" else "v", "t"] +
                         slots[used:used + len(cls.parameters)])
        used += len(cls.parameters)
        calls.append(f"f{j}({args})")
    if kind == "torque":
        body = f"        v = u\n        return {' + '.join(calls)}\n"
    else:
        body = "        v = u\n" + "".join(f"        v = {c}\n" for c in calls) + "        return v\n"
    src = (f"def hook(omega, theta, i, u, t, {', '.join(slots)}):\n    try:\n{body}"
           "    except Exception:\n        return nan\n")
    exec(compile(src, f"<labkit user {kind} hook>", "exec"), ns)
    if not jit:
        return ns["hook"]
    from numba import cfunc

    return cfunc(kernel.HOOK_SIGNATURE, error_model="numpy")(ns["hook"])


def check_outputs(model, t0: float, dt: float, u, omega, theta, i) -> None:
    """Raise :class:`EffectError` when a simulation with user effects went non-finite.

    ``omega``, ``theta``, ``i``: the states at the step boundaries (``n + 1`` values, the first the start),
    ``u`` the ``n`` commands, ``t0`` [s] the start and ``dt`` [s] the step. The error names the effect whose
    Python function fails at the start of the first step that went non-finite (``t0 + k dt``), with that
    state and its value or exception; or, when each returns a number there, the effects and the time (a
    torque or voltage far too large for the motor).
    """
    omega, theta, i = np.asarray(omega), np.asarray(theta), np.asarray(i)
    bad = ~(np.isfinite(omega[1:]) & np.isfinite(theta[1:]) & np.isfinite(i[1:]))
    if not bad.any():
        return
    k = int(np.flatnonzero(bad)[0])
    state = (float(omega[k]), float(theta[k]), float(i[k]), float(np.asarray(u)[k]), float(t0 + k * dt))
    when = f"t = {state[4]:.6g} s"
    users = [e for e in model.effects if isinstance(e, UserEffect)]
    for e in users:
        args = state + tuple(e.values[p.name] for p in e.parameters)
        try:
            r = e.function(*args)
            r = float(r)
        except Exception as exc:  # the user's code
            raise EffectError(f"effect {e.name!r} ({e.where}): the simulation stopped at {when}: "
                              f"{_call_text(e.function, args)} raised {type(exc).__name__}: {exc}; make it return "
                              f"a finite {e.kind} for every state.") from None
        if not math.isfinite(r):
            raise EffectError(f"effect {e.name!r} ({e.where}): the simulation stopped at {when}: "
                              f"{_call_text(e.function, args)} returned {r!r}; make it return a finite {e.kind} "
                              "for every state (guard divisions and logarithms).")
    names = ", ".join(repr(e.name) for e in users)
    raise EffectError(f"user effect(s) {names}: the simulation went non-finite at {when} (omega = {state[0]:.4g} "
                      "rad/s): the effect's torque or voltage is far too large for the motor; check its sign and size "
                      "(and the parameter's bounds).")


# ----------------------------------------------------------------------------- loading a file of effects

def load_effects(path) -> list[str]:
    """Run the user's file of effects and return the names of the effects it defines.

    The file is the user's own Python code, run by the user (``labkit diagnose FILE --effects
    my_effects.py``); labkit's grading never calls this. A syntax error, an exception while the file
    runs, a bad effect or a file that defines none is one :class:`EffectError` naming the file and line.
    """
    from labkit.safefiles import read_text

    p = Path(os.fspath(path))
    shown = str(path)
    if p.suffix != ".py":
        raise EffectError(f"--effects {shown!r}: expected a Python file of effects (my_effects.py).")
    if not p.exists():
        raise EffectError(f"--effects {shown!r} does not exist; check the path (current folder: {os.getcwd()!r}).")
    try:
        source = read_text(p, max_bytes=1_000_000, what="effects file", shown=shown)
    except LabkitError as exc:
        raise EffectError(str(exc)) from None
    try:
        code = compile(source, str(p), "exec")
    except SyntaxError as exc:
        raise EffectError(f"{shown}, line {exc.lineno}: {exc.msg}; fix the syntax and run again.") from None
    module = types.ModuleType(f"labkit_user_effects_{abs(hash(str(p.resolve())))}")
    module.__file__ = str(p)
    before = len(_LOADED)
    sys.modules[module.__name__] = module
    try:
        exec(code, module.__dict__)
    except EffectError:
        raise
    except LabkitError as exc:
        raise EffectError(f"{shown}: {exc}") from None
    except Exception as exc:  # the user's code: report it on one line, with its line in the file
        line = next((fr.lineno for fr in reversed(__import__("traceback").extract_tb(exc.__traceback__))
                     if fr.filename == str(p)), "?")
        raise EffectError(f"{shown}, line {line}: running the file raised {type(exc).__name__}: {exc}; "
                          "fix it and run again.") from None
    names = list(dict.fromkeys(_LOADED[before:]))
    if not names:
        raise EffectError(f"{shown} defines no effect: decorate a function with @torque_effect(\"name\", "
                          "params=[Param(...)]) or @voltage_effect(...).")
    return names
