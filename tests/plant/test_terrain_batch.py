"""Fields drawn for the whole batch at once are the fields drawn one by one, from the same streams.

:func:`realise_fields` prepares a batch with no per-field loop, asking each field's generator only for
that field's numbers in the order :func:`realise_field` draws them for one field. Held here: bit for
bit the stack of one-field draws on every field preset, the single-generator batch unchanged, and the
numbers the per-field implementation gave before the batch one replaced it (sums and sums of squares of
every layer, recorded from it for seed 2026), so the random streams are exactly as they were.
"""

import dataclasses

import numpy as np
import pytest

from subsoil.errors import ModelError
from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.plant.soil import realise_soil_line, realise_soil_lines
from subsoil.plant.terrain import LAYERS, realise_field, realise_fields
from subsoil.sim.rng import field_generators
from subsoil.sim.twin import Twin

FIELDS = ("asphalt", "soil-road", "field-a", "field-b")

# recorded from the per-field implementation (one realise_field(..., batch=1) per generator of
# field_generators(2026, 2), 6 m): per layer and field, [sum, sum of squares]
GOLDEN = {
    'asphalt': {
        'clods': [[0.0, 0.0], [0.0, 0.0]],
        'sinkage': [[0.0, 0.0], [0.0, 0.0]],
        'soil': [[7.616087270491436, 0.03545574379151286], [9.667194172290383, 0.05437764452181082]],
        'stubble': [[0.0, 0.0], [0.0, 0.0]],
        'tyre': [[3.0712802095732568, 0.014160363347499216], [7.490683798697248, 0.03532405280733163]],
    },
    'field-a': {
        'clods': [[0.7689050934675756, 0.014295096332414433], [0.18708218646797287, 0.002392845121419647]],
        'sinkage': [[17.189141029092074, 0.16488522342940365], [18.597672972339495, 0.18902369888662252]],
        'soil': [[82.3986322141939, 3.962158962310645], [115.36059976152501, 7.306042083765344]],
        'stubble': [[15.843433596267694, 1.0040322504509893], [17.797434697007727, 1.2359106699087499]],
        'tyre': [[32.45612398149746, 1.0001994319034515], [78.16223072809197, 3.776754517045094]],
    },
    'field-b': {
        'clods': [[0.7765628158779816, 0.007981505616985967], [0.9734938330603726, 0.010469690924616635]],
        'sinkage': [[3.257506809094293, 0.007292317562552634], [3.7542421125482908, 0.008998585896631384]],
        'soil': [[75.7469047264594, 3.389935652497229], [101.8013222586335, 5.763055538379527]],
        'stubble': [[3.110055476485389, 0.03326535787595043], [3.8915652541563155, 0.04581640491521699]],
        'tyre': [[30.24235860476564, 1.0373847259284081], [77.44292423394806, 3.4559519875016314]],
    },
    'soil-road': {
        'clods': [[0.3180746583493238, 0.0049347578493331296], [0.2109493737299048, 0.002211965040907429]],
        'sinkage': [[4.807045370972936, 0.017783002619353824], [5.649464856348752, 0.02309175367955975]],
        'soil': [[39.85401276686997, 0.9436662238246951], [52.862986760723174, 1.5647286930868436]],
        'stubble': [[0.0, 0.0], [0.0, 0.0]],
        'tyre': [[15.961459729658541, 0.3070611334101845], [40.39589413014757, 0.9544628639005708]],
    },
}


@pytest.mark.parametrize("name", FIELDS)
def test_batch_equals_fields_drawn_one_by_one(name):
    field = load_field(name)
    one = [realise_field(field, 12.0, batch=1, rng=g) for g in field_generators(7, 5)]
    gens = field_generators(7, 5)
    batch = realise_fields(field, 12.0, gens)
    assert batch.batch == 5
    np.testing.assert_array_equal(batch.x, one[0].x)
    for layer in LAYERS:
        np.testing.assert_array_equal(getattr(batch, layer), np.concatenate([getattr(s, layer) for s in one]),
                                      err_msg=layer)
    # each generator was asked for exactly its own field's numbers: it goes on where the one-by-one left off
    ref = field_generators(7, 5)
    for g in ref:
        realise_field(field, 12.0, batch=1, rng=g)
    np.testing.assert_array_equal([g.random(3) for g in ref], [g.random(3) for g in gens])


@pytest.mark.parametrize("name", FIELDS)
def test_the_streams_are_those_of_the_per_field_implementation(name):
    surface = realise_fields(load_field(name), 6.0, field_generators(2026, 2))
    for layer, want in GOLDEN[name].items():
        arr = getattr(surface, layer)
        got = np.column_stack([arr.sum(axis=1), (arr**2).sum(axis=1)])
        np.testing.assert_allclose(got, np.array(want), rtol=1e-12, atol=1e-12, err_msg=layer)


def test_one_generator_for_the_batch_is_unchanged():
    # realise_field(batch=n, rng) draws the whole batch from one stream, as before: a different
    # batch from one stream per field, and reproducible from the seed
    field = load_field("field-a")
    a = realise_field(field, 6.0, batch=3, rng=np.random.default_rng(5))
    b = realise_field(field, 6.0, batch=3, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(a.soil, b.soil)
    c = realise_fields(field, 6.0, field_generators(5, 3))
    assert not np.array_equal(a.soil, c.soil)


def test_the_twin_draws_its_fields_in_batch():
    field = load_field("field-b")
    twin = Twin(load_machine(), field, speed_m_s=1.0, length_m=4.0, batch=3, seed=12)
    one = realise_field(field, 4.0, batch=1, rng=field_generators(12, 3)[2])
    np.testing.assert_array_equal(twin.surface.clods[2], one.clods[0])
    np.testing.assert_array_equal(twin.surface.tyre[2], one.tyre[0])


def test_bad_generators_are_refused():
    with pytest.raises(ModelError, match="one per field"):
        realise_fields(load_field("asphalt"), 5.0, [])
    with pytest.raises(ModelError, match="one per field"):
        realise_fields(load_field("asphalt"), 5.0, [np.random.default_rng(1), 3])


@pytest.mark.parametrize("covariance", ["exponential", "gaussian"])
def test_soil_lines_for_the_batch_equal_the_lines_one_by_one(covariance):
    soil = dataclasses.replace(load_field("field-a").soil, covariance=covariance)
    one = [realise_soil_line(soil, -7.0, 0.25, 120, rng=g) for g in field_generators(3, 4)]
    rho, w = realise_soil_lines(soil, -7.0, 0.25, 120, field_generators(3, 4))
    np.testing.assert_array_equal(rho, np.stack([r for r, _ in one]))
    np.testing.assert_array_equal(w, np.stack([m for _, m in one]))


def test_the_twins_interpolation_is_numpys_row_by_row():
    from subsoil.sim.twin import _interp_rows

    xp = -7.0 + 0.25 * np.arange(60)
    fp = np.random.default_rng(0).normal(1.4, 0.1, size=(3, xp.size))
    grid = -7.0 + 0.01 * np.arange(1475)
    # points in any order, and in order (a surface grid, with points before the first and past the last knot)
    for x in (np.concatenate([[-7.5, xp[0], xp[-1], xp[-1] + 0.3], grid]),
              np.concatenate([[-7.5], grid, [xp[-1], xp[-1] + 0.3]])):
        np.testing.assert_array_equal(_interp_rows(x, xp, fp), np.stack([np.interp(x, xp, row) for row in fp]))
