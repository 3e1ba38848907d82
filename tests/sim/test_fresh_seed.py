"""``fresh_seed``: the seed a user gave, else a new one from the system's entropy."""

from subsoil.sim.trials import fresh_seed


def test_a_given_seed_is_kept_even_zero():
    assert fresh_seed(0) == 0 and fresh_seed(4294967295) == 4294967295


def test_no_seed_draws_a_new_32_bit_one_each_time():
    seeds = {fresh_seed() for _ in range(8)}
    assert len(seeds) == 8 and all(0 <= s < 2**32 for s in seeds)
