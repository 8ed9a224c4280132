"""A task large enough for the re-sorted storage (pyflow.engine.order: from N = 10,000
on) checkpoints its storage order into the store and resumes from it bit for bit."""
import numpy as np

from pyflow import store
from pyflow.engine.order import SORT_EVERY, SORT_MIN_N
from pyflow.ensemble.config import parse_config
from pyflow.ensemble.task import TaskRun

from configs import config


def test_a_re_sorted_task_checkpoints_and_resumes_bit_for_bit(tmp_path):
    # 4,500 steps: re-sorts at steps 0, 2,000 and 4,000; a checkpoint at 2,500
    cfg = parse_config(config(model={"N": SORT_MIN_N, "sigma_obs": 10.0, "f_ext": 1e-2},
                              run={"realizations": 1, "t_max": 450.0, "energy_every": 10.0,
                                   "checkpoint_every": 250.0},
                              arrest={"window": 100.0}))
    task = cfg.tasks()[0]
    whole = TaskRun(cfg, task)
    assert whole.sim.sort_every == SORT_EVERY
    whole.run_to_end()
    out = tmp_path / "s.h5"
    store.create(out, cfg.text, {"config_canonical": ""})
    first = TaskRun(cfg, task)
    first.advance()
    while not first.at_checkpoint():
        first.advance()
    assert first.step == 2500
    store.write_checkpoint(out, task, first.checkpoint())
    ck = store.read_checkpoint(out, task)
    order = ck["state"]["order"]
    assert order.shape == (SORT_MIN_N,) and not np.array_equal(order, np.arange(SORT_MIN_N))
    again = TaskRun(cfg, task)
    again.restore(ck)
    again.run_to_end()
    for k, v in whole.traces.items():
        assert np.array_equal(again.traces[k], v, equal_nan=True), k
    a, b = whole.sim.get_state(), again.sim.get_state()
    assert set(a) == set(b) and all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)
