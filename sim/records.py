"""Frozen value records that the simulation loop builds at its rates.

The loop builds a few hundred small immutable values a second (measurements, truth
samples, estimates, innovation tests, autopilot outputs). A ``@dataclass(frozen=True)``
would do, but its generated ``__init__`` has to set each field through
``object.__setattr__`` (frozen instances refuse plain assignment), one call per field.
:func:`record` keeps everything else of the frozen dataclass (``==``, hashing,
``repr``, ``dataclasses.replace`` / ``asdict`` / ``fields``, no iteration) and gives it an
``__init__`` that fills the instance dict in one ``dict.update``, generated from the
class's own fields, so no field list is kept by hand. ``benchmarks/bench_sim.py --micro``
prints what the two ``__init__`` cost.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, fields


def record(cls: type) -> type:
    """``@dataclass(frozen=True)`` whose ``__init__`` fills the instance dict at once.

    The ``__init__`` takes the fields in order, positionally or by keyword, with their
    defaults (plain defaults only: no ``default_factory``, no ``__post_init__``). The
    class must not use ``__slots__``: the fields live in the instance dict.
    """
    cls = dataclass(frozen=True, init=False)(cls)
    names, params, namespace = [], [], {}
    for f in fields(cls):
        if f.default_factory is not MISSING:
            raise TypeError(f"{cls.__name__}.{f.name}: a record takes plain defaults only")
        names.append(f.name)
        if f.default is MISSING:
            params.append(f.name)
        else:
            namespace[f"_default_{f.name}"] = f.default
            params.append(f"{f.name}=_default_{f.name}")
    assignments = ", ".join(f"{n}={n}" for n in names)
    exec(f"def __init__(self, {', '.join(params)}):\n"  # noqa: S102 - our own field names
         f"    self.__dict__.update({assignments})\n", namespace)
    init = namespace["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__module__ = cls.__module__
    init.__doc__ = f"Build a {cls.__name__} from its fields (in order, or by name)."
    cls.__init__ = init
    return cls
