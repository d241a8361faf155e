"""A thin FMPy wrapper that steps an FMI 2.0 Co-Simulation FMU by variable names.

The model description is read once and the value references of each variable group (``tau`` for
``tau[1]..tau[n]``, ``h`` for a scalar) are resolved once into ctypes arrays, so a tick costs one
``fmi2SetReal``, one ``fmi2DoStep`` and one ``fmi2GetReal`` through FMPy. Time is an integer tick
count: ``do_step(k)`` steps from ``k*dt`` to ``(k+1)*dt`` without accumulating float time.
Every FMI error becomes a :class:`PlantError` naming the FMI function, its status and what the FMU
logged about it.
"""

from __future__ import annotations

import ctypes
import re
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

from bridge.errors import RunFailed
from plant_fmu import unpacked

_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
_ELEMENT = re.compile(r"^(?P<base>.+)\[(?P<index>\d+)\]$")


class PlantError(RunFailed):
    """An FMI call failed: `function` and `status` say which and how, `messages` what the FMU logged."""

    def __init__(self, function: str, status: int | None, messages: Sequence[str] = (), detail: str = ""):
        self.function = function
        self.status = status
        self.messages = list(messages)
        label = _STATUS[status] if status is not None and 0 <= status < len(_STATUS) else "no instance"
        text = f"{function} failed ({label})"
        if detail:
            text += f": {detail}"
        if self.messages:
            text += ": " + "; ".join(self.messages)
        super().__init__(text)


class _Group:
    """The value references of one variable group, with a reusable buffer for its values."""

    def __init__(self, name: str, vrs: list[int], causality: str):
        self.name = name
        self.causality = causality
        self.size = len(vrs)
        self.vrs = (ctypes.c_uint * self.size)(*vrs)
        self.buffer = np.zeros(self.size)
        self.pointer = self.buffer.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def _groups(model_description) -> dict[str, _Group]:
    members: dict[str, list[tuple[int, int, str]]] = {}
    for v in model_description.modelVariables:
        if v.type != "Real":
            continue
        m = _ELEMENT.match(v.name)
        base, index = (m["base"], int(m["index"])) if m else (v.name, 0)
        members.setdefault(base, []).append((index, v.valueReference, v.causality))
    groups = {}
    for base, items in members.items():
        items.sort()
        groups[base] = _Group(base, [vr for _, vr, _ in items], items[0][2])
    return groups


class FmuStepper:
    """One instance of an FMU, initialised and ready to step with a fixed communication step `dt`.

    `start_values` sets parameters before initialisation, by group name (``{"q0": [...], "h": 1e-3}``).
    """

    def __init__(self, fmu: str | Path, dt: float, *, start_values: Mapping[str, object] | None = None,
                 instance_name: str = "plant", logging_on: bool = False):
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        self.path = Path(fmu)
        self.dt = float(dt)
        self.model_description = read_model_description(str(self.path))
        cs = self.model_description.coSimulation
        if cs is None:
            raise PlantError("read_model_description", None, detail=f"{self.path} is not a Co-Simulation FMU")
        self.groups = _groups(self.model_description)
        outputs = [g for g in self.groups.values() if g.causality == "output"]
        self._outputs = _Group("outputs", [vr for g in outputs for vr in g.vrs], "output")
        self._inputs = {g.name: g for g in self.groups.values() if g.causality == "input"}
        self._output_slices, start = {}, 0
        for g in outputs:
            self._output_slices[g.name] = slice(start, start + g.size)
            start += g.size
        self._messages: list[str] = []
        self._logged = 0
        shared = unpacked.shared(self.path)
        self._own_unzipdir = shared is None  # a temporary folder of this instance's, deleted on close
        self._unzipdir = str(shared) if shared else extract(str(self.path), tempfile.mkdtemp(prefix="mtjsim-fmu-"))
        self._logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = type(self._callbacks.allocateMemory)()  # NULL
        self._callbacks.freeMemory = type(self._callbacks.freeMemory)()
        self._fmu = FMU2Slave(guid=self.model_description.guid, unzipDirectory=self._unzipdir,
                              modelIdentifier=cs.modelIdentifier, instanceName=instance_name)
        self._logging_on = logging_on
        self._state = None
        self._instantiated = False
        try:
            self._instantiate()
            self._initialise(start_values or {})
        except BaseException:
            self.close()
            raise

    # -- FMI plumbing ---------------------------------------------------------------------------

    def _log(self, env, instance, status, category, message):
        text = message.decode("utf-8", "replace").replace("%%", "%") if message else ""
        self._messages.append(text)
        self._logged += 1
        del self._messages[:-20]

    def _call(self, function: str, *args) -> int:
        """Calls `function` as FMPy loaded it (its ctypes function: FMPy's per-call wrapper would add
        a microsecond to each of the tick's three calls), turning a failed status into a PlantError."""
        logged = self._logged
        status = self._fmu._functions[function](*args)
        if status > 1:  # fmi2OK = 0, fmi2Warning = 1
            raise self._error(function, status, logged)
        return status

    def _error(self, function: str, status: int | None, logged_before: int) -> PlantError:
        new = self._logged - logged_before
        return PlantError(function, status, self._messages[-new:] if new else [])

    def _instantiate(self) -> None:
        resources = (Path(self._unzipdir) / "resources").as_uri()
        component = self._fmu._functions["fmi2Instantiate"](
            self._fmu.instanceName.encode(), 1, self.model_description.guid.encode(), resources.encode(),
            ctypes.byref(self._callbacks), 0, 1 if self._logging_on else 0)
        if not component:
            raise PlantError("fmi2Instantiate", None, self._messages[-5:])
        self._fmu.component = component
        self._instantiated = True
        self._do_step_fn = self._fmu._functions["fmi2DoStep"]
        self._get_fn = self._fmu._functions["fmi2GetReal"]
        self._set_fn = self._fmu._functions["fmi2SetReal"]

    def _initialise(self, start_values: Mapping[str, object]) -> None:
        c = self._fmu.component
        self._call("fmi2SetupExperiment", c, 0, 0.0, 0.0, 0, 0.0)
        for name, value in start_values.items():
            self._set(name, value, allowed=("parameter", "input"))
        self._call("fmi2EnterInitializationMode", c)
        self._call("fmi2ExitInitializationMode", c)

    def _group(self, name: str) -> _Group:
        try:
            return self.groups[name]
        except KeyError:
            raise KeyError(f"{self.path.name} has no variable {name!r}; it has {', '.join(self.groups)}") from None

    def _set(self, name: str, value, allowed: tuple[str, ...]) -> None:
        g = self._group(name)
        if g.causality not in allowed:
            raise ValueError(f"{name} is a{'n' if g.causality[0] in 'aeio' else ''} {g.causality}; "
                             f"only {' or '.join(allowed)} variables can be set here")
        values = np.asarray(value, dtype=float).reshape(-1)
        if values.size != g.size:
            raise ValueError(f"{name} has {g.size} element(s), got {values.size}")
        g.buffer[:] = values
        self._call("fmi2SetReal", self._fmu.component, g.vrs, g.size, g.pointer)

    # -- the interface ----------------------------------------------------------------------------

    def set_inputs(self, **values) -> None:
        """Sets input groups by name, e.g. ``set_inputs(tau=[1.0, 0.0])``; held over the next step."""
        for name, value in values.items():
            g = self._inputs.get(name)
            if g is None:
                self._set(name, value, allowed=("input",))  # raises the right error
                continue
            if type(value) is np.ndarray and value.shape == g.buffer.shape:
                g.buffer[:] = value  # the usual case: one array of the right size
            elif np.ndim(value) != 1 or len(value) != g.size:
                raise ValueError(f"{name} has {g.size} element(s), got {np.size(value)}")
            else:
                g.buffer[:] = value
            logged = self._logged
            status = self._set_fn(self._fmu.component, g.vrs, g.size, g.pointer)
            if status > 1:
                raise self._error("fmi2SetReal", status, logged)

    def do_step(self, k: int) -> None:
        """Steps from t = k·dt to (k+1)·dt."""
        self._advance(k * self.dt, self.dt)

    def _advance(self, t: float, h: float) -> None:
        logged = self._logged
        status = self._do_step_fn(self._fmu.component, t, h, 1)
        if status > 1:
            raise self._error("fmi2DoStep", status, logged)

    def do_step_switched(self, k: int, at: float, first: Mapping[str, object], then: Mapping[str, object]) -> None:
        """Steps tick k with the inputs `first` over its first `at` seconds and `then` over the rest: two doSteps,
        H₁ = at and H₂ = dt − at (a command that lands within the tick); `at` ≤ 0 is `then` throughout, `at` ≥ dt
        `first` throughout (one doStep)."""
        if at <= 0.0 or at >= self.dt:
            self.set_inputs(**(then if at <= 0.0 else first))
            self.do_step(k)
            return
        t = k * self.dt
        self.set_inputs(**first)
        self._advance(t, at)
        self.set_inputs(**then)
        self._advance(t + at, self.dt - at)

    def get(self, name: str) -> np.ndarray:
        """The current values of one variable group (a copy)."""
        g = self._group(name)
        self._call("fmi2GetReal", self._fmu.component, g.vrs, g.size, g.pointer)
        return g.buffer.copy()

    def outputs(self) -> dict[str, np.ndarray]:
        """All output groups, e.g. ``{"q": array, "qd": array}``, read with one fmi2GetReal."""
        g = self._outputs
        logged = self._logged
        status = self._get_fn(self._fmu.component, g.vrs, g.size, g.pointer)
        if status > 1:
            raise self._error("fmi2GetReal", status, logged)
        return {name: g.buffer[part].copy() for name, part in self._output_slices.items()}

    def reset(self, start_values: Mapping[str, object] | None = None) -> None:
        """Back to t = 0 with the default (or the given) parameters, initialised again."""
        self._call("fmi2Reset", self._fmu.component)
        self._initialise(start_values or {})

    def save_state(self):
        """A snapshot of the FMU (fmi2GetFMUstate); restore it with :meth:`restore_state`."""
        state = ctypes.c_void_p()
        self._call("fmi2GetFMUstate", self._fmu.component, ctypes.byref(state))
        return state

    def restore_state(self, state) -> None:
        self._call("fmi2SetFMUstate", self._fmu.component, state)

    def free_state(self, state) -> None:
        self._call("fmi2FreeFMUstate", self._fmu.component, ctypes.byref(state))

    def close(self) -> None:
        """Terminates and frees the instance, unloads the library, deletes its own unpacked FMU."""
        fmu, self._fmu = getattr(self, "_fmu", None), None
        if fmu is not None:
            if self._instantiated:
                # terminate is refused in some states (before initialisation): free anyway
                fmu._functions["fmi2Terminate"](fmu.component)
                fmu._functions["fmi2FreeInstance"](fmu.component)
                self._instantiated = False
            fmu.freeLibrary()
        if getattr(self, "_unzipdir", None):
            if self._own_unzipdir:
                shutil.rmtree(self._unzipdir, ignore_errors=True)
            self._unzipdir = None

    def __enter__(self) -> FmuStepper:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        self.close()
