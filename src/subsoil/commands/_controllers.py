"""The ``--controller`` option shared by trial-like commands: none, a design type, lqg, or a JSON file."""

from __future__ import annotations

from pathlib import Path

from ..errors import DataError

__all__ = ["DESIGN_TYPES", "add_controller", "add_plant", "controller_from_arg", "design_lqg_for"]  # and design_for_machine, lazily

from ..controllers.types import DESIGN_TYPES  # noqa: E402 (the one list of type names)


def __getattr__(name: str):
    # the design library (python-control) is imported when a command designs, not at start-up
    if name == "design_for_machine":
        from ..design.for_machine import design_for_machine  # noqa: PLC0415

        return design_for_machine
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def add_controller(parser, default: str = "none") -> None:
    parser.add_argument("--controller", default=default, metavar="none|p|lead|pid|pidf|lqg|FILE.json",
                        help="no control, a controller designed now on the preset's hitch with the paper's "
                             "specs, lqg (designed now for the pass's field and speed, estimating the tine's "
                             "depth from its commands and the sensors the estimation preset's inputs name), "
                             "or a controller JSON from 'subsoil design' (default %(default)s)")


def add_plant(parser) -> None:
    parser.add_argument("--plant", metavar="MODEL.json",
                        help="design model for --controller p|lead|pid|pidf, e.g. from 'subsoil identify --out' "
                             "(default: the machine preset's reduced model)")


def design_lqg_for(machine, field_name: str, speed_m_s: float, *, setpoint_m: float, settings=None,
                   fs: float | None = None, field=None, estimation=None, **options) -> dict:
    """The controller JSON of the LQG with preview for a pass of ``machine`` on the field preset
    ``field_name`` (or its loaded ``field``) at ``speed_m_s``: at ``fs`` (default the control rate of
    ``settings``, the simulation preset's by default) with their computation delay, on the estimation
    preset's inputs and the wheel's error identified on that field (or the given ``estimation``);
    ``options`` (sensors, weights, a target activity) go to ``design_lqg``."""
    from ..design.lqg import design_lqg  # noqa: PLC0415
    from ..estimation.settings import load_estimation  # noqa: PLC0415
    from ..plant.field import load_field  # noqa: PLC0415
    from ..sim.settings import load_sim_settings  # noqa: PLC0415

    settings = settings or load_sim_settings()
    return design_lqg(machine, load_field(field_name) if field is None else field, speed_m_s=speed_m_s,
                      fs=settings.control_rate if fs is None else fs, setpoint_m=setpoint_m,
                      computation_delay=settings.computation_delay,
                      estimation=load_estimation(field=field_name) if estimation is None else estimation, **options)


def controller_from_arg(value: str, machine, settings, plant_path: str | None = None, *, field=None,
                        speed_m_s: float | None = None, sensor: str = "wheel", force: bool = False,
                        field_name: str | None = None):
    """(run-time controller or None, label) for a ``--controller`` value; a design type is designed on
    the model JSON at ``plant_path`` when given; "lqg" is designed for ``field`` (the preset
    ``field_name``, whose identified wheel error the estimation preset may hold) at ``speed_m_s``,
    reading the estimation preset's inputs (``sensor`` is only the depth the trial reports as measured).
    A controller JSON file whose loop around ``machine`` would be unstable is refused unless ``force``
    (:mod:`subsoil.design.loop_check`)."""
    from ..controllers.factory import from_json
    from ..design.for_machine import design_for_machine
    from ..lti import load_model, read_json

    if plant_path and value not in DESIGN_TYPES:  # silently unused, the user would think the trial used it
        raise DataError(f"--plant is the model a --controller {'|'.join(DESIGN_TYPES)} is designed on; "
                        f"it has no use with --controller {value}")
    if value == "none":
        return None, "none"
    if value == "lqg":
        if field is None or speed_m_s is None:
            raise DataError("--controller lqg is designed for a pass's field and speed; this command has neither")
        obj = design_lqg_for(machine, field_name, speed_m_s, setpoint_m=settings.setpoint_depth, settings=settings,
                             field=field)
        return from_json(obj), "lqg"
    if value in DESIGN_TYPES:
        plant = load_model(plant_path)[0] if plant_path else None
        label = f"{value} (on {Path(plant_path).name})" if plant_path else value
        return from_json(design_for_machine(value, machine, settings, plant)), label
    path = Path(value)
    if not path.is_file():
        raise DataError(f"--controller: {value!r} is neither none, {', '.join(DESIGN_TYPES)} nor a controller JSON file")
    obj = read_json(path, "controller")
    ctrl = from_json(obj, str(path))  # a malformed file is named before its loop is checked
    from ..design.loop_check import check_loop, refuse_unsafe  # noqa: PLC0415

    refuse_unsafe(check_loop(obj, machine), str(path), force=force)
    return ctrl, f"{obj.get('type', '?')} ({path.name})"
