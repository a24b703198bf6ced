"""The objectives' NumPy value and gradient, which L-BFGS-B's loop takes, against the torch objectives and autograd."""

import numpy as np
import pytest
import torch

from activegrasp.active.arm_bald import BaldObjective
from activegrasp.active.arm_thompson import MemberObjective
from activegrasp.active.arms import UncertaintyObjective
from activegrasp.models import GraspModel
from activegrasp.planning.map_inference import MapObjective


def _model(members: int, random_prior: float = 0.0) -> GraspModel:
    torch.manual_seed(2)
    m = GraspModel(members, random_prior, random_prior_seed=5).eval()
    m.set_normalisation(torch.randn(100, 14) * 0.3 + 0.1, torch.rand(10, 3) * 0.2 + 0.05)
    with torch.no_grad():  # LayerNorm gains and biases off their initial 1 and 0, the members apart
        for p in [*m.classifier.parameters(), *m.prior.parameters()]:
            p.add_(0.3 * torch.randn_like(p))
    return m


def _member(m):
    o = MemberObjective(m, 0.5)
    o.member = m.n_members - 1
    return o


OBJECTIVES = {
    "map": lambda m: MapObjective(m, 0.5),
    "map, lower bound": lambda m: MapObjective(m, 0.5, 1.0),
    "uncertainty": UncertaintyObjective,
    "member": _member,
    "bald": lambda m: BaldObjective(m, beta=0.1, ref_quantile=0.5),  # the median: half the batch under it
}


@pytest.mark.parametrize("members, random_prior", [(1, 0.0), (5, 0.0), (5, 1.5)])
@pytest.mark.parametrize("name", list(OBJECTIVES))
def test_the_numpy_objective_is_the_torch_one(name, members, random_prior):
    m = _model(members, random_prior)
    objective = OBJECTIVES[name](m)
    obj = torch.randn(1, 103, dtype=torch.float64)
    q = (m.q_mean + torch.randn(64, 14) * m.q_std).double().requires_grad_(True)
    v = objective.bind(obj)(q).value
    (g,) = torch.autograd.grad(v.sum(), q)
    nv, ng = objective.bind_numpy(obj)(q.detach().numpy())
    np.testing.assert_allclose(nv, v.detach().numpy(), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ng, g.numpy(), rtol=1e-8, atol=1e-10 * max(np.abs(g.numpy()).max(), 1e-3))


def test_the_switch_gives_autograd_back():
    objective = MapObjective(_model(1), 0.5)
    assert objective.bind_numpy(torch.zeros(1, 103, dtype=torch.float64)) is not None
    objective.numpy_gradient = False
    assert objective.bind_numpy(torch.zeros(1, 103, dtype=torch.float64)) is None


def test_the_environment_switch_reaches_a_new_process_and_its_record():
    import os
    import subprocess
    import sys

    code = ("from activegrasp.planning.numpy_objective import NumpyGradient; from activegrasp.provenance import machine; "
            "print(NumpyGradient.numpy_gradient, machine().get('planning_gradient'))")
    env = {**os.environ, "ACTIVEGRASP_AUTOGRAD_PLANNING": "1"}
    assert subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout.split() == \
        ["False", "autograd"]
    env.pop("ACTIVEGRASP_AUTOGRAD_PLANNING")
    assert subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout.split() == \
        ["True", "None"]
