"""Build an assist law from the configuration (shared by the assist node, replay and the CLI)."""

from __future__ import annotations

from daemon.assist import AssistLaw, ConventionalAssist, NoAssist, ProposedAssist

METHODS = ("proposed", "conventional", "none")


def make_assist(config, method: str | None = None) -> AssistLaw:
    """The assist law ``method`` (default: ``assist.method``) with the configured parameters."""
    method = method or config.assist.method
    footprint = dict(half_width=config.robot.D, length=config.robot.length)
    if method == "proposed":
        return ProposedAssist(
            **footprint, f_max=config.device.f_max, tracking=config.tracking, **vars_of(config.proposed)
        )
    if method == "conventional":
        return ConventionalAssist(
            **footprint, f_max=config.device.f_max, omega_th=config.proposed.Omega_th, **vars_of(config.conventional)
        )
    if method == "none":
        return NoAssist(**footprint, omega_th=config.proposed.Omega_th)
    raise ValueError(f"assist.method: must be one of {', '.join(METHODS)}; got {method!r}")


def vars_of(params) -> dict:
    """The fields of a params dataclass as keyword arguments."""
    return {name: getattr(params, name) for name in params.__dataclass_fields__}
