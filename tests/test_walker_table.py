"""The bundled walker's speeds against the CPG's, as docs/pd_laws.md tabulates them (the table the README
quotes from: 0.881 against 1.000 m/s at u0 = 4, 2.1 % slow at 4.15, within 1.3 % from 4.3 up).

Three u0 of the 16 are walked, for the table's 10 s (speed over the second 5 s): the two slowest rows and
one from the plateau; the whole table is ``walk.py --u0 <all 16>``'s, left to that bench.
"""
from pathlib import Path

import pytest

from biped import closed_loop
from biped.simulate import simulate_walkers
from leakyrnn.commands.walk import BUNDLED_NETWORK

TABLE = Path(__file__).resolve().parents[1] / "docs" / "pd_laws.md"
CHECKED_U0 = (4.0, 4.15, 5.5)


def quoted_rows() -> dict:
    """{u0: (CPG speed, CPG distance, segment-law speed, its % against the CPG, distance)} of the table."""
    text = TABLE.read_text()
    start = text.index("| u0 | CPG speed (m/s) | CPG distance (m) | segment: speed |")
    rows = {}
    for line in text[start:].splitlines()[2:]:
        if not line.startswith("|"):
            break
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        rows[float(cells[0])] = (float(cells[1]), float(cells[2]), float(cells[3]),
                                 float(cells[4].replace("−", "-").rstrip(" %")), float(cells[5]))
    return rows


def test_the_table_lists_all_16_u0():
    assert len(quoted_rows()) == 16


@pytest.fixture(scope="module")
def walks():
    network = closed_loop.load_network(BUNDLED_NETWORK)
    return simulate_walkers(CHECKED_U0, 10.0), closed_loop.drive_with_network(network, CHECKED_U0, 10.0)


@pytest.mark.parametrize("k", range(len(CHECKED_U0)), ids=[f"u0={u:g}" for u in CHECKED_U0])
def test_the_bundled_walker_walks_as_the_table_says(walks, k):
    cpg, walk = walks
    cpg_speed, cpg_distance, speed, percent, distance = quoted_rows()[CHECKED_U0[k]]
    assert not walk.fell[k] and not cpg.fell[k]
    assert round(cpg.speed[k].item(), 3) == cpg_speed and round(cpg.distance[k].item(), 2) == cpg_distance
    assert round(walk.speed[k].item(), 3) == speed and round(walk.distance[k].item(), 2) == distance
    assert round(100 * (walk.speed[k] / cpg.speed[k] - 1).item(), 1) == percent
