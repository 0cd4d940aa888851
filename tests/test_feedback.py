"""biped.feedback: a controller that senses the body at every network step, stepped through LeakyRNNCell."""

import pytest
import torch

from biped.closed_loop import drive_with_network, load_network
from biped.feedback import NetworkController, Senses, drive_with_controller

U0 = [0.8, 1.3]


@pytest.fixture(scope="module")
def network():
    return load_network("biped/networks/walker.pt")


def test_a_sensor_blind_cell_controller_walks_the_open_loop_walk(network):
    open_loop = drive_with_network(network, U0, 3.0)
    closed = drive_with_controller(NetworkController(network, U0), U0, 3.0)
    for name in ("reference", "angles", "hip"):
        torch.testing.assert_close(getattr(closed, name), getattr(open_loop, name), rtol=0, atol=1e-12, msg=name)
    assert torch.equal(closed.contact, open_loop.contact) and torch.equal(closed.fell, open_loop.fell)
    torch.testing.assert_close(closed.speed, open_loop.speed, rtol=0, atol=1e-12)


def test_the_controller_senses_the_body_one_sample_ahead(network):
    """Sample j comes from the body at sample j - 2's time (j >= 2; 1 and 2 from the start), and sees
    the previous sample as its output; at record_hz = 100 the recorded angles are what it sensed."""
    network_controller, seen = NetworkController(network, U0), []

    def controller(senses: Senses):
        seen.append(senses)
        return network_controller(senses)

    result = drive_with_controller(controller, U0, 1.0)
    assert len(seen) == 100  # samples 1..100 of 1 s at 100 Hz; sample 0 is the posture
    assert [s.time for s in seen[:4]] == [0.0, 0.0, 0.01, 0.02]
    for j, senses in enumerate(seen[1:], start=2):
        k = j - 2
        assert torch.equal(senses.angles, result.angles[k]), j
        assert torch.equal(senses.contact.bool(), result.contact[k]), j
        assert senses.rates.shape == (2, 4)
        if j < result.reference.shape[0]:
            assert torch.equal(senses.output, result.reference[j - 1]), j


def test_a_controller_reading_the_angles_changes_the_walk(network):
    def inputs(senses: Senses):  # u0 raised by the right thigh's lead over the left one
        u0 = torch.tensor(U0, dtype=torch.float64) + 0.5 * (senses.angles[:, 0] - senses.angles[:, 1])
        return torch.stack([u0, torch.full_like(u0, 0.5)], dim=1)

    blind = drive_with_controller(NetworkController(network, U0), U0, 2.0)
    sensing = drive_with_controller(NetworkController(network, U0, inputs), U0, 2.0)
    assert (sensing.angles - blind.angles).abs().max() > 1e-3


def test_a_controller_returning_the_wrong_shape_is_refused():
    with pytest.raises(ValueError, match=r"the controller must return a \(2, 4\) tensor of θ1..θ4, got \(4,\)"):
        drive_with_controller(lambda senses: torch.zeros(4, dtype=torch.float64), U0, 0.1)
