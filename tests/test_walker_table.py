"""The bundled walkers' speeds against the CPG's, as the docs tabulate them (the tables the README quotes):
biped/networks/walker.pt in docs/biped.md#bundled-walker (within 2.4 % of the CPG at all 16 u0), and the
imitation network it was fine-tuned from, biped/networks/walker_imitation.pt, in docs/pd_laws.md (0.881
against 1.000 m/s at u0 = 4, 2.1 % slow at 4.15).

Three u0 of the 16 are walked, for the tables' 10 s (speed over the second 5 s): the two slowest rows of
the imitation network and one from the plateau; the whole tables are ``walk.py --u0 <all 16>``'s, left
to that bench.
"""
from pathlib import Path

import pytest

from biped import closed_loop
from biped.simulate import simulate_walkers
from thesis.commands.walk import BUNDLED_NETWORK

DOCS = Path(__file__).resolve().parents[1] / "docs"
IMITATION_NETWORK = BUNDLED_NETWORK.with_name("walker_imitation.pt")
CHECKED_U0 = (4.0, 4.15, 5.5)


def table_rows(path: Path, header: str) -> dict:
    """{u0: [the other cells as numbers]} of the markdown table that starts with ``header`` in ``path``."""
    text = path.read_text()
    rows = {}
    for line in text[text.index(header):].splitlines()[2:]:
        if not line.startswith("|"):
            break
        cells = [cell.strip().replace("−", "-").rstrip(" %") for cell in line.strip("|").split("|")]
        rows[float(cells[0])] = [float(cell) for cell in cells[1:]]
    return rows


def quoted() -> dict:
    """{network: {u0: (CPG speed, CPG distance, speed, its % against the CPG, distance)}} from the docs."""
    fine_tuned = table_rows(DOCS / "biped.md", "| u0 | CPG (m/s) | imitation (m/s) | vs CPG | fine-tuned (m/s) |")
    imitation = table_rows(DOCS / "pd_laws.md", "| u0 | CPG speed (m/s) | CPG distance (m) | segment: speed |")
    return {BUNDLED_NETWORK: {u: (r[0], r[5], r[3], r[4], r[7]) for u, r in fine_tuned.items()},
            IMITATION_NETWORK: {u: tuple(r[:5]) for u, r in imitation.items()}}


def test_the_tables_list_all_16_u0_and_agree_on_the_imitation_network():
    tables = quoted()
    assert [len(rows) for rows in tables.values()] == [16, 16]
    in_biped_md = table_rows(DOCS / "biped.md", "| u0 | CPG (m/s) | imitation (m/s) | vs CPG | fine-tuned (m/s) |")
    for u, (cpg_speed, cpg_distance, speed, percent, distance) in tables[IMITATION_NETWORK].items():
        assert in_biped_md[u][:3] + [in_biped_md[u][5], in_biped_md[u][6]] == [cpg_speed, speed, percent,
                                                                                cpg_distance, distance]


@pytest.fixture(scope="module")
def walks():
    cpg = simulate_walkers(CHECKED_U0, 10.0)
    return cpg, {path: closed_loop.drive_with_network(closed_loop.load_network(path), CHECKED_U0, 10.0)
                 for path in (BUNDLED_NETWORK, IMITATION_NETWORK)}


@pytest.mark.parametrize("path", [BUNDLED_NETWORK, IMITATION_NETWORK], ids=lambda path: path.name)
@pytest.mark.parametrize("k", range(len(CHECKED_U0)), ids=[f"u0={u:g}" for u in CHECKED_U0])
def test_the_bundled_walkers_walk_as_the_tables_say(walks, path, k):
    cpg, networks = walks
    walk = networks[path]
    cpg_speed, cpg_distance, speed, percent, distance = quoted()[path][CHECKED_U0[k]]
    assert not walk.fell[k] and not cpg.fell[k]
    assert round(cpg.speed[k].item(), 3) == cpg_speed and round(cpg.distance[k].item(), 2) == cpg_distance
    assert round(walk.speed[k].item(), 3) == speed and round(walk.distance[k].item(), 2) == distance
    assert round(100 * (walk.speed[k] / cpg.speed[k] - 1).item(), 1) == percent
