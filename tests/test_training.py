"""Training pieces: the EMA warm-up and average, and the warm-up cosine learning-rate schedule."""

import torch

from vita_bench.training.ema import EMA
from vita_bench.training.schedule import warmup_cosine


def test_ema_warmup_decay_and_average():
    model = torch.nn.Linear(2, 1, bias=False)
    ema = EMA(model, max_decay=0.9999)
    with torch.no_grad():
        model.weight.fill_(1.0)
    ema.update(model)  # first update: decay 0 -> copy
    assert ema.decay() == 0.0 and torch.equal(ema.model.weight, model.weight)
    with torch.no_grad():
        model.weight.fill_(3.0)
    ema.update(model)  # decay (1 + 1) / (10 + 1)
    expected = 1.0 * (2 / 11) + 3.0 * (9 / 11)
    torch.testing.assert_close(ema.model.weight, torch.full_like(model.weight, expected))


def test_warmup_cosine_schedule():
    opt = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=1.0)
    sched = warmup_cosine(opt, warmup_steps=10, total_steps=110)
    lrs = []
    for _ in range(111):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert lrs[0] == 0.0 and abs(lrs[5] - 0.5) < 1e-9 and abs(lrs[10] - 1.0) < 1e-9
    assert abs(lrs[60] - 0.5) < 1e-9 and lrs[110] < 1e-9
