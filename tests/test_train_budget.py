"""The recipe's time budget (train._fit_budget): the plan shrinks to what fits, and grows back
towards the recipe's epochs when later epochs run faster, until the LR decay has started."""
from crog_ros.model.train import _fit_budget


def state_after(epoch_minutes, planned=20, milestones=(16,), epochs=None, current=None):
    times = [m * 60.0 for m in epoch_minutes]
    return {"epoch": len(times), "epochs": epochs or planned,
            "milestones": list(current or milestones), "orig_epochs": planned,
            "orig_milestones": list(milestones), "elapsed_s": sum(times) * 1.05,
            "history": [{"epoch": i + 1, "epoch_s": t} for i, t in enumerate(times)]}


def test_a_slow_first_epoch_shrinks_the_plan_and_faster_ones_grow_it_back():
    state = state_after([5.6])  # 92 min budget: 14 more epochs of 5.9 min (with overhead) fit
    _fit_budget(state, 92.0, 5.6 * 60)
    assert state["epochs"] == 15 and state["milestones"] == [12]
    state["history"] += [{"epoch": 2, "epoch_s": 3.6 * 60}, {"epoch": 3, "epoch_s": 3.1 * 60}]
    state.update(epoch=3, elapsed_s=(5.6 + 3.6 + 3.1) * 60 * 1.05)
    _fit_budget(state, 92.0, 3.1 * 60)
    # median 3.6 min (x 1.05 overhead): 20 more fit; capped at the recipe's 20
    assert state["epochs"] == 20 and state["milestones"] == [16]


def test_the_plan_never_grows_past_the_recipe_or_after_the_decay_started():
    fast = state_after([1.0, 1.0])
    _fit_budget(fast, 92.0, 60.0)
    assert fast["epochs"] == 20 and fast["milestones"] == [16]  # unchanged: it is the plan
    decayed = state_after([5.0] * 14, epochs=16, current=(13,))
    _fit_budget(decayed, 200.0, 60.0)
    assert decayed["epochs"] == 16 and decayed["milestones"] == [13]


def test_an_epoch_slower_than_the_median_is_the_estimate():
    state = state_after([3.0, 3.0, 3.0, 12.0])  # the machine got busy
    _fit_budget(state, 60.0, 12.0 * 60)
    # 60 - 21 * 1.05 = 37.95 min left, 12 * 1.05 = 12.6 min an epoch: 3 more
    assert state["epochs"] == 7 and state["milestones"] == [6]
