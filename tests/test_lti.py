"""Model JSON round trip and its validation."""

import control
import numpy as np
import pytest

from subsoil.errors import DataError
from subsoil.lti import from_json, load_model, save_model, siso_tf, to_json, factored


def test_round_trip(tmp_path):
    g = control.tf([0.197], [1, 5.128, 5.259])
    obj = to_json(g, meta={"source": "test"})
    save_model(tmp_path / "m.json", obj)
    back, raw = load_model(tmp_path / "m.json")
    np.testing.assert_allclose(back.num[0][0], [0.197])
    np.testing.assert_allclose(back.den[0][0], [1, 5.128, 5.259])
    assert raw["meta"] == {"source": "test"} and raw["dt"] == 0.0


def test_roundoff_leading_terms_are_dropped():
    # ss -> tf leaves a ~1e-14 s^2 term in front of a constant numerator
    ss = control.ss(control.tf([0.197], [1, 5.128, 5.259]))
    g = siso_tf(ss)
    assert len(g.num[0][0]) == 1
    assert factored(g) == "0.197 / (s + 3.711) (s + 1.417)" or factored(g) == "0.197 / (s + 1.417) (s + 3.711)"


BAD = [
    ({"kind": "ss"}, r"'kind' must be \"tf\""),
    ({"kind": "tf", "num": [1], "den": []}, r"'den' must be a non-empty list"),
    ({"kind": "tf", "num": [1, 2, 3], "den": [1, 2]}, r"improper model"),
    ({"kind": "tf", "num": [1], "den": [0, 1]}, r"leading coefficient of 'den' is zero"),
    ({"kind": "tf", "num": [float("nan")], "den": [1, 1]}, r"non-finite coefficient"),
    ({"kind": "tf", "num": [True], "den": [1, 1]}, r"'num' must be a list of numbers"),  # float(True) is 1.0
    ({"kind": "tf", "num": [1], "den": ["1", 1]}, r"'den' must be a list of numbers"),  # and float("1") is 1.0
    ({"kind": "tf", "num": [1], "den": [1, 1], "dt": -1}, r"'dt' must be 0"),
    ([1, 2], r"a model JSON object is expected"),
]


@pytest.mark.parametrize("obj, message", BAD)
def test_bad_model_json(obj, message):
    with pytest.raises(DataError, match=message):
        from_json(obj)


def test_missing_and_garbled_files(tmp_path):
    with pytest.raises(DataError, match="no such model file"):
        load_model(tmp_path / "absent.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(DataError, match="not valid JSON"):
        load_model(tmp_path / "bad.json")
