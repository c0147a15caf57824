"""The Note's printed numbers, within their printed digits, and its one misprint."""

import numpy as np
import pytest

import tetherjax as tj
from tetherjax._paper.reproduction import (
    TABLE1_PRINTED,
    agrees_to_print,
    steady_state_rows,
    table1_rows,
    unstable_mode_locus,
)


def test_agrees_to_print_rounds_at_the_printed_digit():
    assert agrees_to_print(1.0132e5, 1.01e5, 3)
    assert not agrees_to_print(1.016e5, 1.01e5, 3)
    assert agrees_to_print(-6.4151e-7, -6.42e-7, 3)
    assert not agrees_to_print(213.3, 427.0, 3)


@pytest.mark.parametrize("row", table1_rows(), ids=lambda r: r.quantity)
def test_table1_reproduced(row):
    assert row.reproduced, f"{row.quantity}: computed {row.computed:.5e}, printed {row.printed:.3e}"


def test_table1_covers_every_printed_entry():
    assert len(table1_rows()) == 5 * 2 * len(TABLE1_PRINTED)


def test_steady_state_and_eq21_reproduced_except_tension():
    rows = {r.quantity: r for r in steady_state_rows()}
    for name in ("X_s", "Z_s", "l_s", "rhs of Eq. (21)"):
        assert rows[name].reproduced, name
    # The documented discrepancy: the equations give half the printed tension.
    tension = rows["T_s"]
    assert not tension.reproduced and "427" in tension.note
    eq = tj.equilibrium(tj.Params.paper())
    assert np.isclose(tension.computed, 500.0 * 3 * 1.18e-3**2 * float(eq.l), rtol=1e-12)
    assert np.isclose(tension.computed, 213.3, rtol=1e-3)
    assert np.isclose(tension.printed / tension.computed, 2.0, rtol=2e-3)


def test_note_normalisation_matches_table1_convention():
    vals, vecs = tj.eigenmodes(tj.Params.paper())
    x, z = (np.asarray(v) for v in tj.note_mode_shape(vecs))
    np.testing.assert_allclose(np.abs(x) ** 2 + np.abs(z) ** 2, 1.0, rtol=1e-13)
    assert np.all(x >= 0)


def test_unstable_mode_locus_is_a_growing_slender_ellipse():
    t, z, x, s = unstable_mode_locus(periods=8)
    assert s.real > 0
    first, last = slice(0, len(t) // 8), slice(-len(t) // 8, None)
    assert np.abs(z[last]).max() > 1.3 * np.abs(z[first]).max()  # growing
    assert np.abs(x).max() < 0.25 * np.abs(z).max()  # slender: mostly along-track
