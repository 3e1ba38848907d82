"""Thin helpers over python-control: model JSON <-> TransferFunction, and readable factored forms.

Model JSON (docs/structure.md) is the file a user keeps between commands::

    {"kind": "tf", "num": [...], "den": [...], "dt": 0, "input": "V", "output": "m", "meta": {...}}

Coefficients are highest power first, as in python-control; ``dt`` is 0 for continuous time or the
sample time in seconds.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import control
import numpy as np

from .errors import DataError

__all__ = [
    "UNIT_SCALE", "to_json", "from_json", "read_json", "load_model", "save_model", "to_jsonable", "factored", "poles_list", "dc_gain", "siso_tf", "coefficients", "tf_coefficients",
]


def _coeffs(value: Any, key: str, where: str) -> list[float]:
    if not isinstance(value, list) or not value:
        raise DataError(f"{where}: '{key}' must be a non-empty list of numbers")
    # JSON numbers only: float() would also take true, false and numeric strings
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise DataError(f"{where}: '{key}' must be a list of numbers")
    out = [float(v) for v in value]
    if not all(math.isfinite(v) for v in out):
        raise DataError(f"{where}: '{key}' has a non-finite coefficient")
    return out


def tf_coefficients(sys: Any) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator coefficients (float, highest power first) of a SISO system, as
    python-control holds them."""
    tf = control.tf(sys)
    return (np.atleast_1d(np.squeeze(tf.num[0][0])).astype(float),
            np.atleast_1d(np.squeeze(tf.den[0][0])).astype(float))


def coefficients(sys: Any, rtol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator of a SISO system, with round-off leading terms removed.

    A state-space to transfer-function conversion leaves numerator terms of order 1e-14 in front of
    the real ones (spurious zeros at 1e13); any leading coefficient below ``rtol`` times the largest
    is dropped.
    """
    num, den = tf_coefficients(sys)
    scale = max(np.max(np.abs(num)), np.finfo(float).tiny)
    first = np.flatnonzero(np.abs(num) > rtol * scale)
    num = num[first[0]:] if first.size else np.zeros(1)
    return num, den


def siso_tf(sys: Any) -> control.TransferFunction:
    """SISO TransferFunction of ``sys`` with the round-off of :func:`coefficients` removed."""
    num, den = coefficients(sys)
    return control.tf(num, den, control.tf(sys).dt)


def to_json(sys: Any, *, input: str = "V", output: str = "m", meta: dict | None = None) -> dict:
    """Model JSON of a SISO LTI system (a StateSpace is converted to its transfer function).

    Parameters
    ----------
    sys : control.TransferFunction or control.StateSpace
        Single-input single-output, continuous or discrete.
    input, output : str
        Units of the input and the output ("V" and "m" for a hitch model).
    meta : dict, optional
        Free-form record kept with the model (the fit, its source).

    Returns
    -------
    dict
        ``{"kind": "tf", "num", "den", "dt", "input", "output", "meta"}``, coefficients highest power
        first, round-off leading numerator terms removed (:func:`coefficients`); ``dt`` 0 in continuous
        time.

    Examples
    --------
    The reconstructed design model of the paper's eq. (5), 0.197 m/V over the hitch poles:

    >>> import control
    >>> gt = control.tf([0.197], [1.0, 5.128, 5.259])
    >>> obj = to_json(gt, meta={"source": "eq. 5"})
    >>> obj["num"], obj["den"], obj["dt"], obj["input"], obj["output"]
    ([0.197], [1.0, 5.128, 5.259], 0.0, 'V', 'm')
    >>> factored(from_json(obj))
    '0.197 / (s + 3.711) (s + 1.417)'
    """
    tf = control.tf(sys)
    if tf.ninputs != 1 or tf.noutputs != 1:
        raise DataError(f"model JSON holds one input and one output, got {tf.ninputs}x{tf.noutputs}")
    num, den = coefficients(tf)
    return {
        "kind": "tf",
        "num": num.tolist(),
        "den": den.tolist(),
        "dt": float(tf.dt) if tf.dt not in (None, True) else 0.0,
        "input": input,
        "output": output,
        "meta": dict(meta or {}),
    }


#: SI value of one of each unit a model JSON may name for its input or output: a model identified in
#: mm or driven in mV is converted on reading, never taken for one in m per V.
UNIT_SCALE = {"m": ("m", 1.0), "cm": ("m", 1e-2), "mm": ("m", 1e-3),
              "V": ("V", 1.0), "mV": ("V", 1e-3)}


def _unit_factor(obj: dict, key: str, want: str, where: str) -> float:  # want: "m" or "V"
    """SI per unit of ``obj[key]`` (absent: ``want``), refusing a unit of another quantity."""
    got = obj.get(key, want)
    if not isinstance(got, str) or got not in UNIT_SCALE or UNIT_SCALE[got][0] != UNIT_SCALE[want][0]:
        known = ", ".join(u for u, (si, _) in UNIT_SCALE.items() if si == UNIT_SCALE[want][0])
        raise DataError(f"{where}: '{key}' must be a unit of {'length' if want == 'm' else 'voltage'} "
                        f"({known}), got {got!r}")
    return UNIT_SCALE[got][1]


def from_json(obj: Any, where: str = "model", *, allow_improper: bool = False,
              units: tuple[str, str] | None = None) -> control.TransferFunction:
    """TransferFunction from a model JSON object, checked field by field.

    ``allow_improper`` admits a numerator of higher order than the denominator (an ideal PID's C(s));
    plants are always proper. With ``units = (input, output)`` the model is returned in those SI units:
    a model JSON in mm or mV (its ``input``/``output`` fields, :data:`UNIT_SCALE`) is scaled, and one in
    a unit of another quantity is refused.

    Parameters
    ----------
    obj : dict
        Model JSON (:func:`to_json`).
    where : str
        Names the object in error messages (a file name, ``controller: discrete``).
    allow_improper : bool
        Accept more zeros than poles.
    units : tuple of str, optional
        SI units ``(input, output)`` the caller works in, e.g. ``("V", "m")`` for a hitch model.

    Returns
    -------
    control.TransferFunction
        Continuous when ``dt`` is 0, else discrete with that sample time (s).

    Raises
    ------
    DataError
        One line naming the bad field: not an object, ``kind`` not "tf", ``num``/``den`` not lists of
        finite numbers, a zero leading denominator coefficient, an improper model, a bad ``dt``.

    Examples
    --------
    >>> g = from_json({"kind": "tf", "num": [1.0], "den": [1.0, -0.5], "dt": 0.1})
    >>> g.dt, dc_gain(g)
    (0.1, 2.0)
    >>> from_json({"kind": "ss"}, "hitch.json")
    Traceback (most recent call last):
    ...
    subsoil.errors.DataError: hitch.json: 'kind' must be "tf", got 'ss'
    """
    if not isinstance(obj, dict):
        raise DataError(f"{where}: a model JSON object is expected")
    if obj.get("kind") != "tf":
        raise DataError(f"{where}: 'kind' must be \"tf\", got {obj.get('kind')!r}")
    num = _coeffs(obj.get("num"), "num", where)
    den = _coeffs(obj.get("den"), "den", where)
    if den[0] == 0.0:
        raise DataError(f"{where}: leading coefficient of 'den' is zero")
    if len(num) > len(den) and not allow_improper:
        raise DataError(f"{where}: improper model (numerator order above denominator order)")
    dt = obj.get("dt", 0)
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or dt < 0 or not math.isfinite(dt):
        raise DataError(f"{where}: 'dt' must be 0 (continuous) or a positive sample time in s")
    if units is not None:
        # y_SI = G y_unit-per-u_unit: scale the gain by (SI per output unit) / (SI per input unit)
        gain = _unit_factor(obj, "output", units[1], where) / _unit_factor(obj, "input", units[0], where)
        num = [c * gain for c in num]
    return control.tf(num, den, float(dt) if dt else 0)


def read_json(path: str | Path, what: str) -> Any:
    """The JSON object in ``path``; a missing file, a directory or bad JSON is one ``DataError`` line
    naming ``what`` the file should have been (the one reader of the JSON files users hand over)."""
    path = Path(path)
    if path.is_dir():
        raise DataError(f"{path}: is a directory, expected a {what} file")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataError(f"{path}: no such {what} file") from None
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except UnicodeDecodeError:
        raise DataError(f"{path}: not valid JSON (not UTF-8 text)") from None


def load_model(path: str | Path, units: tuple[str, str] = ("V", "m")) -> tuple[control.TransferFunction, dict]:
    """Read a model JSON file; return the TransferFunction (in ``units``, default a hitch's V to m) and the
    raw object."""
    obj = read_json(path, "model")
    return from_json(obj, str(path), units=units), obj


def to_jsonable(obj: Any) -> Any:
    """numpy scalars and arrays to plain JSON; non-finite floats to null."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def save_model(path: str | Path, obj: dict) -> None:
    """Write a model (or controller) JSON object (numpy values made plain, see :func:`to_jsonable`)."""
    Path(path).write_text(json.dumps(to_jsonable(obj), indent=2) + "\n")


def poles_list(sys: Any) -> list[list[float]]:
    """Poles as ``[real, imag]`` pairs, sorted by magnitude (JSON friendly)."""
    p = sorted(np.atleast_1d(control.poles(sys)), key=lambda c: (abs(c), c.imag))
    return [[float(c.real), float(c.imag)] for c in p]


def dc_gain(sys: Any) -> float:
    """Static gain as a float (python-control returns a 0-d array or complex)."""
    return float(np.real(control.dcgain(sys)))


def _factor(roots: np.ndarray, var: str, tol: float = 1e-9) -> str:
    """Readable product of real first-order and complex second-order factors."""
    parts = []
    done = np.zeros(len(roots), bool)
    for i, r in enumerate(roots):
        if done[i]:
            continue
        done[i] = True
        if abs(r.imag) <= tol * max(1.0, abs(r)):
            if abs(r) <= tol:
                parts.append(var)
            else:
                parts.append(f"({var} {'+' if -r.real >= 0 else '-'} {abs(r.real):.4g})")
        else:
            # pair with its conjugate: (s - r)(s - r*) = s^2 - 2 Re(r) s + |r|^2
            j = next(k for k in range(i + 1, len(roots)) if not done[k] and abs(roots[k] - r.conjugate()) < 1e-6 * abs(r))
            done[j] = True
            b, c = -2 * r.real, abs(r) ** 2
            parts.append(f"({var}^2 {'+' if b >= 0 else '-'} {abs(b):.4g} {var} + {c:.4g})")
    return " ".join(parts) if parts else "1"


def factored(sys: Any) -> str:
    """``k (s + a)(s^2 + b s + c) / (...)`` form of a SISO transfer function.

    Real roots give first-order factors, complex pairs second-order ones, four significant digits.

    Examples
    --------
    >>> import control
    >>> factored(control.tf([2.0, 2.0], [1.0, 2.0, 5.0, 0.0]))
    '2 (s + 1) / (s^2 + 2 s + 5) s'
    """
    var = "z" if control.tf(sys).isdtime(strict=True) else "s"
    num, den = coefficients(sys)
    k = num[0] / den[0]
    zeros = np.roots(num) if len(num) > 1 else np.array([])
    poles = np.roots(den) if len(den) > 1 else np.array([])
    top = _factor(zeros, var)
    bottom = _factor(poles, var)
    top = f"{k:.4g}" if top == "1" else f"{k:.4g} {top}"
    return f"{top} / {bottom}"
