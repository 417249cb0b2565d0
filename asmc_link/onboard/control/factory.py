"""Build the configured flight controller from YAML section `controller` (a small registry by type name).

Registered: asmc, smc, fts (Labbadi-Cherkaoui [13], control/fts.py), pid (control/pid.py); further
controllers register a builder with `register`. The names are declared once, in
`asmc_link.common.rules.CONTROLLER_TYPES` (what the configuration accepts as controller.type; common cannot import
onboard): this module checks at import that it has a builder for each built-in name, and `register` adds the name
there too.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from asmc_link.common.config import register_controller_type
from asmc_link.common.rules import BUILTIN_CONTROLLERS
from asmc_link.common.vehicle import VehicleParams
from asmc_link.onboard.control.asmc import ASMC, ASMCConfig
from asmc_link.onboard.control.base import Controller
from asmc_link.onboard.control.fts import FTS, FTSConfig
from asmc_link.onboard.control.pid import PID, PIDConfig
from asmc_link.onboard.control.smc import SMC, SMCConfig

Builder = Callable[[Mapping[str, Any], VehicleParams], Controller]


def _asmc(cfg: Mapping[str, Any], nominal: VehicleParams) -> Controller:
    return ASMC(nominal, ASMCConfig.from_dict(cfg["asmc"]), saturation=cfg.get("saturation", "tanh"))


def _smc(cfg: Mapping[str, Any], nominal: VehicleParams) -> Controller:
    return SMC(nominal, SMCConfig.from_dict(cfg["smc"]), saturation=cfg.get("saturation", "tanh"))


def _fts(cfg: Mapping[str, Any], nominal: VehicleParams) -> Controller:
    return FTS(nominal, FTSConfig.from_dict(cfg["fts"]), saturation=cfg.get("saturation", "tanh"))


def _pid(cfg: Mapping[str, Any], nominal: VehicleParams) -> Controller:
    return PID(nominal, PIDConfig.from_dict(cfg["pid"]), saturation=cfg.get("saturation", "tanh"))


REGISTRY: dict[str, Builder] = {"asmc": _asmc, "smc": _smc, "fts": _fts, "pid": _pid}
if set(REGISTRY) != set(BUILTIN_CONTROLLERS):  # the one list of names and the builders must agree
    raise ImportError(f"controller builders {sorted(REGISTRY)} != rules.BUILTIN_CONTROLLERS {BUILTIN_CONTROLLERS}")


def register(name: str, builder: Builder) -> None:
    """Add a controller type: builder(controller_cfg, nominal) -> Controller."""
    if name in REGISTRY:
        raise ValueError(f"controller type {name!r} is already registered")
    REGISTRY[name] = builder
    register_controller_type(name)  # controller.type: <name> is then valid in the configuration


def make_controller(controller_cfg: Mapping[str, Any], nominal: VehicleParams) -> Controller:
    """The controller named by controller_cfg['type'], built from its own subsection and the nominal model."""
    kind = controller_cfg.get("type")
    builder = REGISTRY.get(kind)  # type: ignore[arg-type]
    if builder is None:
        raise ValueError(f"unknown controller type {kind!r}; allowed: {', '.join(sorted(REGISTRY))}")
    return builder(controller_cfg, nominal)
