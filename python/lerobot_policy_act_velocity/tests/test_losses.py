"""The loss against the fixture shared with the Rust tests, and against LeRobot ACT's terms."""

from __future__ import annotations

import importlib.util
import json

import pytest
import torch
from helpers import REPO, SCRIPTS

from lerobot_policy_act_velocity.losses import (
    consistency_loss,
    kl_divergence,
    masked_l1,
    policy_loss,
)

FIXTURE = REPO / "tonav-policy" / "tests" / "loss_fixture.json"


def _cases():
    return json.loads(FIXTURE.read_text())["cases"]


def _inputs(case):
    s = case["shape"]
    shape = (s["batch"], s["steps"], s["joints"])

    def chunk(name):
        return torch.tensor(case[name], dtype=torch.float64).reshape(shape)

    is_pad = None
    if case["is_pad"] is not None:
        is_pad = torch.tensor(case["is_pad"], dtype=torch.bool).reshape(shape[:2])
    mu = torch.tensor(case["mu"], dtype=torch.float64).reshape(s["batch"], -1) if case["mu"] else None
    ls = (
        torch.tensor(case["log_sigma_x2"], dtype=torch.float64).reshape(s["batch"], -1)
        if case["log_sigma_x2"]
        else None
    )
    return (
        chunk("predicted_position"),
        chunk("predicted_velocity"),
        chunk("label_position"),
        chunk("label_velocity"),
        is_pad,
        mu,
        ls,
    )


def test_fixture_covers_the_cases():
    cases = _cases()
    assert any(c["is_pad"] is None for c in cases) and any(c["is_pad"] is not None for c in cases)
    assert any(c["mu"] for c in cases) and any(not c["mu"] for c in cases)
    assert any(c["weights"]["kl"] != 10.0 for c in cases)
    for c in cases:
        assert 2 <= c["shape"]["batch"] <= 3 and c["shape"]["steps"] == 5 and c["shape"]["joints"] == 3


@pytest.mark.parametrize("case", _cases(), ids=lambda c: c["name"])
def test_loss_matches_fixture(case):
    terms = policy_loss(*_inputs(case), **case["weights"])
    for name in ("position", "velocity", "consistency", "kl", "total"):
        assert getattr(terms, name).item() == pytest.approx(case["expected"][name], abs=1e-6, rel=0), name


def test_fixture_is_what_the_script_writes(tmp_path):
    spec = importlib.util.spec_from_file_location("make_loss_fixture", SCRIPTS / "make_loss_fixture.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert json.loads(json.dumps(module.fixture())) == json.loads(FIXTURE.read_text())


def test_rust_doc_example():
    # tonav-policy/src/losses.rs, `policy_loss` doc test.
    terms = policy_loss(
        torch.tensor([[[0.0], [0.1]]], dtype=torch.float64),
        torch.tensor([[[3.0], [3.0]]], dtype=torch.float64),
        torch.zeros(1, 2, 1, dtype=torch.float64),
        torch.tensor([[[3.0], [0.0]]], dtype=torch.float64),
        None,
        None,
        None,
    )
    assert terms.position.item() == pytest.approx(0.05)
    assert terms.velocity.item() == pytest.approx(1.5)
    assert abs(terms.consistency.item()) < 1e-9
    assert terms.total.item() == pytest.approx(0.05 + 0.1 * 1.5)


def test_terms_are_lerobot_act_expressions():
    g = torch.Generator().manual_seed(0)
    pred, label = torch.randn(3, 6, 4, generator=g), torch.randn(3, 6, 4, generator=g)
    is_pad = torch.zeros(3, 6, dtype=torch.bool)
    is_pad[1, 4:] = True
    is_pad[2, :] = True
    # LeRobot ACTPolicy.forward, verbatim in meaning.
    abs_err = torch.nn.functional.l1_loss(label, pred, reduction="none")
    valid = ~is_pad.unsqueeze(-1)
    expected = (abs_err * valid).sum() / (valid.sum() * abs_err.shape[-1]).clamp_min(1)
    assert torch.equal(masked_l1(pred, label, is_pad), expected)
    mu, ls = torch.randn(3, 5, generator=g), torch.randn(3, 5, generator=g)
    expected_kl = (-0.5 * (1 + ls - mu.pow(2) - ls.exp())).sum(-1).mean()
    assert torch.equal(kl_divergence(mu, ls), expected_kl)
    # Everything padded: 0, not NaN (clamp to >= 1 valid element / term).
    all_pad = torch.ones(3, 6, dtype=torch.bool)
    assert masked_l1(pred, label, all_pad).item() == 0.0
    assert consistency_loss(pred, label, all_pad).item() == 0.0


def test_consistency_counts_pairs_of_valid_steps():
    dt = 0.5
    q = torch.tensor([[[0.0], [1.0], [3.0], [3.0]]])  # slopes 2, 4, 0
    qd = torch.tensor([[[2.0], [0.0], [0.0], [9.0]]])  # residuals 0, 4, 0
    assert consistency_loss(q, qd, None, dt).item() == pytest.approx(4.0 / 3.0)
    pad = torch.tensor([[False, False, True, True]])  # only the pair (0, 1)
    assert consistency_loss(q, qd, pad, dt).item() == pytest.approx(0.0)
    pad = torch.tensor([[False, False, False, True]])  # pairs (0,1), (1,2)
    assert consistency_loss(q, qd, pad, dt).item() == pytest.approx(2.0)


def test_loss_is_differentiable():
    inputs = [t.clone().requires_grad_(True) for t in _inputs(_cases()[1])[:4]]
    case = _cases()[1]
    rest = _inputs(case)[4:]
    mu, ls = (t.clone().requires_grad_(True) for t in rest[1:])
    terms = policy_loss(*inputs, rest[0], mu, ls, **case["weights"])
    terms.total.backward()
    assert all(t.grad is not None and torch.isfinite(t.grad).all() for t in (*inputs[:2], mu, ls))
