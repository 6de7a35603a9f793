"""The estimator interface: check_pair's errors, the Estimator protocol, and which estimators have a network."""

import pytest
import torch

from endomotion.estimation.base import Estimator, EstimatorOutput, check_pair, network_of


def test_check_pair_accepts_equal_float_rgb_batches():
    check_pair(torch.rand(2, 3, 24, 32), torch.rand(2, 3, 24, 32))
    check_pair(torch.rand(1, 3, 8, 8, dtype=torch.float64), torch.rand(1, 3, 8, 8, dtype=torch.float64))


@pytest.mark.parametrize("a, b, needle", [
    (torch.rand(3, 24, 32), torch.rand(3, 24, 32),
     r"img_t must be a \(B, 3, H, W\) tensor, got torch.Size\(\[3, 24, 32\]\)"),
    (torch.rand(1, 1, 24, 32), torch.rand(1, 1, 24, 32), "img_t must be a"),
    (torch.rand(1, 3, 24, 32), torch.rand(1, 4, 24, 32), "img_tn must be a"),
    (torch.rand(1, 3, 24, 32), [[0.0]], "img_tn must be a .* got <class 'list'>"),
    (torch.zeros(1, 3, 24, 32, dtype=torch.uint8), torch.rand(1, 3, 24, 32), "img_t must be float in"),
    (torch.rand(1, 3, 24, 32), torch.rand(2, 3, 24, 32), r"img_t \(1, 3, 24, 32\) and img_tn \(2, 3, 24, 32\) differ"),
])
def test_check_pair_errors(a, b, needle):
    with pytest.raises(ValueError, match=needle):
        check_pair(a, b)


class Still:
    name = "still"

    def estimate(self, img_t, img_tn):
        return EstimatorOutput(torch.zeros(len(img_t), 4, 2), torch.ones(len(img_t), dtype=torch.bool))


def test_protocol_and_network_of():
    assert isinstance(Still(), Estimator) and not isinstance(object(), Estimator)
    assert network_of(Still()) is None
    net = torch.nn.Linear(2, 2)
    deep = Still()
    deep.model = net
    assert network_of(deep) is net
    scripted = Still()
    scripted.model, scripted.module = "not a module", net  # the authors' TorchScript adapter keeps .module
    assert network_of(scripted) is net
