"""The object selector: candidate parts, their features, fitting, and its place in decoding."""
import numpy as np
import pytest
import torch

from crog_ros.model import selector as S
from crog_ros.model.checkpoint import model_from_checkpoint, save_checkpoint
from crog_ros.model.crog import CROG
from crog_ros.model.fit_selector import fit, selection_stats
from crog_ros.model.predictor import postprocess
from crog_ros.model.presets import get_preset
from crog_ros.model.relations import Relation
from crog_ros.model.tokenizer import tokenize_with_flags
from crog_ros.model.transforms import letterbox_affine, output_affine

GRID = 40
PHRASES = {"leftmost": "pick the leftmost bowl", "rightmost": "pick the rightmost bowl",
           "furthest": "grab the furthest bowl", "closest": "grab the closest bowl"}


def disc(cx, cy, r=3, size=GRID):
    yy, xx = np.mgrid[:size, :size]
    return (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r


def scene(rng, k=3):
    """k separated discs; the network's mask probability backs a random one most."""
    while True:
        centres = rng.uniform(5, GRID - 5, size=(k, 2))
        d = np.linalg.norm(centres[:, None] - centres[None], axis=-1)
        if d[np.triu_indices(k, 1)].min() > 9:
            break
    prob = np.zeros((GRID, GRID), np.float32)
    for i, (x, y) in enumerate(centres):
        prob[disc(x, y)] = 0.5 + 0.4 * (i == rng.integers(k))
    return centres, prob


def dataset(n, seed):
    rng = np.random.default_rng(seed)
    k = S.MAX_CANDIDATES
    data = {"feats": np.zeros((n, k, S.NUM_FEATURES), np.float32),
            "valid": np.zeros((n, k), bool), "iou": np.zeros((n, k), np.float32)}
    words = []
    for i in range(n):
        centres, prob = scene(rng)
        parts = S.candidates(prob)
        loc = list(PHRASES)[rng.integers(len(PHRASES))]
        words.append(PHRASES[loc])
        cx = np.array([np.nonzero(p)[1].mean() for p in parts])
        cy = np.array([np.nonzero(p)[0].mean() for p in parts])
        # image up = further from the camera
        target = {"leftmost": cx.argmin(), "rightmost": cx.argmax(),
                  "furthest": cy.argmin(), "closest": cy.argmax()}[loc]
        data["feats"][i, : len(parts)] = S.candidate_features(parts, {"mask": prob})
        data["valid"][i, : len(parts)] = True
        data["iou"][i, target] = 1.0
    data["tokens"] = tokenize_with_flags(words, 17, warn=False)[0].numpy().astype(np.int64)
    data["family"] = np.array(["location"] * n)
    return data


def test_candidates_are_the_connected_parts_largest_first():
    prob = np.zeros((GRID, GRID), np.float32)
    prob[disc(8, 8, 2)] = 0.3
    prob[disc(30, 30, 5)] = 0.2
    prob[disc(20, 5, 2)] = 0.05  # under CANDIDATE_THRESHOLD
    parts = S.candidates(prob)
    assert len(parts) == 2
    assert parts[0].sum() > parts[1].sum() and parts[0][30, 30] and parts[1][8, 8]
    assert S.candidates(np.zeros((GRID, GRID), np.float32)) == []


def test_features_say_where_a_part_lies_among_the_others_and_to_the_anchor():
    prob = np.zeros((GRID, GRID), np.float32)
    parts = [disc(8, 20), disc(30, 20)]
    for p in parts:
        prob[p] = 0.6
    f = S.candidate_features(parts, {"mask": prob})
    col = {name: i for i, name in enumerate(S.FEATURES)}
    assert f[0, col["from_left"]] == 0 and f[1, col["from_right"]] == 0
    assert f[0, col["rank_x"]] == 0 and f[1, col["rank_x"]] == 1
    assert not f[:, col["anchor_found"]].any()
    anchor = np.zeros((GRID // 2, GRID // 2), np.float32)  # stride-8 map
    anchor[8:12, 8:12] = 0.9  # between the two parts, in grid units ~ x 20
    f = S.candidate_features(parts, {"mask": prob, "anchor": anchor})
    assert f[:, col["anchor_found"]].all()
    assert f[0, col["anchor_dx"]] < 0 < f[1, col["anchor_dx"]]
    assert f[0, col["anchor_cos"]] == pytest.approx(-1, abs=0.1)


def test_a_faint_anchor_places_the_relation_only_under_a_lower_anchor_threshold():
    prob = np.zeros((GRID, GRID), np.float32)
    parts = [disc(8, 20), disc(30, 20)]
    for p in parts:
        prob[p] = 0.6
    anchor = np.zeros((GRID // 2, GRID // 2), np.float32)
    anchor[8:12, 8:12] = 0.4  # the anchor head is unsure of the cup
    maps = {"mask": prob, "anchor": anchor}
    col = S.FEATURES.index("anchor_found")
    assert not S.candidate_features(parts, maps)[:, col].any()  # the old selectors' 0.5
    faint = S.candidate_features(parts, maps, anchor_threshold=0.3)
    assert faint[:, col].all()
    assert faint[0, S.FEATURES.index("anchor_dx")] < 0 < faint[1, S.FEATURES.index("anchor_dx")]


def test_gate_keeps_the_part_and_lifts_its_peak():
    prob = np.zeros((GRID, GRID), np.float32)
    a, b = disc(8, 8), disc(30, 30)
    prob[a], prob[b] = 0.9, 0.25
    out = S.gate_to(prob, b)
    assert not out[a].any()
    assert out[b].max() == pytest.approx(1.0) and out[b].min() == pytest.approx(1.0)


@pytest.fixture(scope="module")
def fitted():
    """A small selector fitted on synthetic location expressions, and its val data."""
    torch.manual_seed(0)
    val = dataset(200, 1)
    sel = S.ObjectSelector(49408, embed_dim=16, hidden=32)
    fit(sel, dataset(600, 0), val, epochs=25, lr=5e-3, batch_size=64, progress=False)
    return sel, val


def test_fitted_selector_reads_the_location_word_the_mask_cannot(fitted):
    sel, val = fitted
    stats = selection_stats(sel, val)["all"]
    assert stats["network_accuracy"] < 55  # the mask backs a random part
    assert stats["accuracy"] >= 90, stats


def test_postprocess_masks_the_part_the_selector_picks(fitted):
    sel, _ = fitted
    cfg = get_preset("crog-tiny", input_size=160, detect_ambiguity=True)  # out grid 40
    h, w = 120, 160
    oa = output_affine(letterbox_affine(h, w, cfg.model.input_size)[0], 4)
    prob = np.zeros((GRID, GRID), np.float32)
    prob[disc(8, 20)] = 0.9  # the network prefers the left bowl
    prob[disc(32, 20)] = 0.4
    for text, left in (("pick the rightmost bowl", False), ("pick the leftmost bowl", True)):
        toks = tokenize_with_flags([text], 17, warn=False)[0]
        text_vec = sel.encode_text(toks)[0].detach().numpy()
        dec = postprocess({"mask": prob}, oa, (h, w), cfg,
                          selector=sel, selector_input=S.SelectorInput(text_vec))
        xs = np.nonzero(dec.mask)[1]
        assert len(xs) and ((xs.mean() < w / 2) == left), text
        assert dec.score > 0.5
        assert len(dec.matches) == 1  # the location word decides: not ambiguous
        plain = postprocess({"mask": prob}, oa, (h, w), cfg).mask  # no selector: the network's
        assert np.nonzero(plain)[1].mean() < w / 2


def test_selector_lives_beside_the_network_and_in_its_checkpoint(tmp_path):
    from crog_ros.model.checkpoint import selector_from_checkpoint

    kw = dict(aux_weight=0.5, category_classes=4, proj_skip=(8, 4), category_prior=True,
              spatial_prior=True, instance_prior=True, instance_classes=6)
    cfg = get_preset("crog-tiny", object_selector=True, **kw)
    model = CROG(cfg).eval()
    assert not hasattr(model, "selector")  # a module of the predictor, not of the network
    img = torch.randn(1, 3, cfg.model.input_size, cfg.model.input_size)
    toks = tokenize_with_flags(["the bowl left of the cup"], cfg.model.word_len, warn=False)[0]
    with torch.no_grad():
        act = model.activate(model(img, toks))
    assert {"category", "instance", "anchor"} <= set(act)  # what the selector reads
    sel = S.ObjectSelector(cfg.model.vocab_size, cfg.model.selector_embed,
                           cfg.model.selector_hidden)
    assert not sel.embed.weight.any()  # unseen tokens add nothing
    torch.nn.init.normal_(sel.embed.weight)
    path = save_checkpoint(tmp_path / "s.pt", model, cfg, selector=sel)
    loaded, lcfg, ck = model_from_checkpoint(path)
    assert lcfg.decode.object_selector
    assert torch.equal(selector_from_checkpoint(ck).embed.weight, sel.embed.weight)
    assert selector_from_checkpoint(
        model_from_checkpoint(save_checkpoint(tmp_path / "n.pt", model, cfg))[2]) is None


def test_shipped_selector_tells_objects_of_one_category_apart():
    """Location and relation instructions for every object that admits one, on rendered
    scenes with same-category distractors: the shipped network alone guesses among the
    objects of the named category, with its selector it picks the target. Bars: two thirds
    grounded, and a quarter of the instructions more than without the selector (the figures
    of each shipped selector: models/README.md, "The selector's candidates")."""
    from scenes import render_scenes

    from crog_ros.data.expressions import generate_expression
    from crog_ros.data.phrasing import TRAINING  # as the shipped model was trained
    from crog_ros.metrics import mask_iou
    from crog_ros.model.predictor import Predictor

    with_sel = Predictor.load(num_threads=2)
    assert with_sel.selector is not None
    without = Predictor.load(num_threads=2, use_selector=False)
    grounded = {"with": 0, "without": 0}
    n = 0
    for seed, (rgb, _, _, seg, graph) in enumerate(render_scenes(range(SHIPPED_SCENES), 2)):
        rng = np.random.default_rng(seed)
        for node in graph.referable:
            for family in ("location", "relation"):
                expr = generate_expression(graph, node.uid, family, rng, TRAINING)
                if expr is None:
                    continue
                n += 1
                target = seg == expr.target_uid
                for name, pred in (("with", with_sel), ("without", without)):
                    grounded[name] += mask_iou(pred.predict(rgb, expr.text).mask, target) >= 0.5
    assert n >= 40, n
    assert grounded["with"] >= 2 * n / 3, (grounded, n)
    assert grounded["with"] >= grounded["without"] + n / 4, (grounded, n)


# 56 instructions: on fewer, one instruction more or less moves the share by several percent
SHIPPED_SCENES = 12


def test_selector_does_not_lift_faint_parts_where_the_network_found_nothing(fitted):
    sel, _ = fitted
    cfg = get_preset("crog-tiny", input_size=160)
    h, w = 120, 160
    oa = output_affine(letterbox_affine(h, w, cfg.model.input_size)[0], 4)
    prob = np.zeros((GRID, GRID), np.float32)
    prob[disc(8, 20)] = 0.2  # two faint parts, both under the mask threshold (0.35)
    prob[disc(32, 20)] = 0.15
    toks = tokenize_with_flags(["pick the rightmost bowl"], 17, warn=False)[0]
    text = sel.encode_text(toks)[0].detach().numpy()
    dec = postprocess({"mask": prob}, oa, (h, w), cfg,
                      selector=sel, selector_input=S.SelectorInput(text))
    assert not dec.mask.any() and dec.score < cfg.decode.mask_threshold  # "not found"
    prob[disc(8, 20)] = 0.9  # the network found the left bowl: now the selector may move it
    mask = postprocess({"mask": prob}, oa, (h, w), cfg,
                       selector=sel, selector_input=S.SelectorInput(text)).mask
    assert mask.any() and np.nonzero(mask)[1].mean() > w / 2


def test_an_instruction_that_fits_several_objects_is_answered_as_ambiguous():
    """Fitted with "the bowl" copies whose weight is spread over every bowl, the selector
    stays undecided when only the category is named, and decided when a location word picks
    one: the ambiguity rule fires on the first and not on the second."""
    from crog_ros.model.fit_selector import (
        add_ambiguous,
        ambiguity_stats,
        calibrate_ambiguity_ratio,
    )

    def with_classes(d):
        d["cand_class"] = np.where(d["valid"], 1, 255)
        d["target_class"] = np.ones(len(d["valid"]), np.int64)
        return d

    torch.manual_seed(0)
    train = add_ambiguous(with_classes(dataset(600, 0)), {1: "bowl"}, 17)
    val = add_ambiguous(with_classes(dataset(200, 1)), {1: "bowl"}, 17)
    assert (train["family"] == "ambiguous").sum() == 600
    assert np.allclose(train["soft"][-1][train["valid"][-1]], 1 / 3)
    sel = S.ObjectSelector(49408, embed_dim=16, hidden=32)
    fit(sel, train, val, epochs=25, lr=5e-3, batch_size=64, progress=False)
    stats = ambiguity_stats(sel, val, ratio=0.5)
    assert stats["ambiguous"]["flagged_pct"] >= 80, stats
    assert stats["unique"]["flagged_pct"] <= 10, stats
    # the fit's calibration: the most sensitive ratio within the false-alarm bound
    ratio, sweep = calibrate_ambiguity_ratio(sel, val, 2.0, default=0.5)
    unique = [row["unique"] for row in sweep]
    assert unique == sorted(unique, reverse=True)  # a higher ratio never flags more
    chosen = next(row for row in sweep if row["ratio"] == ratio)
    assert chosen["unique"] <= 2.0 and chosen["ambiguous"] >= 50, sweep
    assert all(row["unique"] > 2.0 for row in sweep if row["ratio"] < ratio)
    assert ambiguity_stats(sel, val, ratio)["unique"]["flagged_pct"] == chosen["unique"]
    # through the decoding: "the bowl" with three bowls fits more than one
    cfg = get_preset("crog-tiny", input_size=160, detect_ambiguity=True)
    oa = output_affine(letterbox_affine(120, 160, cfg.model.input_size)[0], 4)
    prob = np.zeros((GRID, GRID), np.float32)
    for x in (8, 20, 32):
        prob[disc(x, 20)] = 0.7
    for text, ambiguous in (("the bowl", True), ("pick the leftmost bowl", False)):
        vec = sel.encode_text(tokenize_with_flags([text], 17, warn=False)[0])[0].detach().numpy()
        dec = postprocess({"mask": prob}, oa, (120, 160), cfg,
                          selector=sel, selector_input=S.SelectorInput(vec))
        assert (len(dec.matches) > 1) == ambiguous, (text, len(dec.matches))
    # a selector fitted without ambiguous examples is not asked (format 1's)
    vec = sel.encode_text(tokenize_with_flags(["the bowl"], 17, warn=False)[0])[0].detach().numpy()
    plain_cfg = get_preset("crog-tiny", input_size=160)
    assert not postprocess({"mask": prob}, oa, (120, 160), plain_cfg, selector=sel,
                           selector_input=S.SelectorInput(vec)).matches


def test_shipped_model_calls_the_mug_ambiguous_with_two_mugs_and_not_the_black_mug():
    """Two mugs on the table: "the mug" fits both, so perception answers `ambiguous` with both
    masks for the overlay (and so the executor never moves); "the black mug" fits one, and
    perception answers it on the black mug."""
    from scenes import render_scenes

    from crog_ros.metrics import mask_iou
    from crog_ros.model.predictor import Predictor
    from crog_ros.perception import Perception, PerceptionError

    perception = Perception(Predictor.load(num_threads=2))
    ambiguous = answered = 0
    scenes = render_scenes(range(TWO_MUG_SCENES), instances=("coffee_mug_1", "coffee_mug_2"))
    for rgb, depth, _, seg, graph in scenes:
        black = next(n.uid for n in graph.referable if n.label == "coffee_mug_2")
        try:
            perception.run(rgb, depth, "could you pick up the mug")
        except PerceptionError as err:
            if str(err).startswith("ambiguous: 2 objects match"):
                ambiguous += 1
                assert len(err.matches) == 2
        try:
            got = perception.run(rgb, depth, "could you pick up the black mug")
            answered += mask_iou(got.mask, seg == black) >= 0.5
        except PerceptionError as err:
            assert not str(err).startswith("ambiguous"), err
    assert ambiguous >= TWO_MUG_SCENES - 1 and answered >= TWO_MUG_SCENES - 1, (ambiguous,
                                                                                answered)


TWO_MUG_SCENES = 4


def test_shipped_model_answers_not_found_for_a_kind_of_object_not_in_view():
    """Asked for a kind of object that is not on the table, perception answers "not found"
    (so the executor never moves); asked for one that is there once, it finds that one. Three
    absent categories a scene, every present one that is unique; 12 rendered scenes of the
    less tidy world. On them the shipped model refused 32 of 36 absent asks and found 53 of
    66 present objects (models/README.md, "Asked for what is not there")."""
    from scenes import render_scenes

    from crog_ros.metrics import mask_iou
    from crog_ros.model.predictor import Predictor
    from crog_ros.perception import Perception, PerceptionError
    from crog_ros.sim.catalog import Catalog

    perception = Perception(Predictor.load(num_threads=2))
    kinds = sorted(Catalog.load().categories)
    rng = np.random.default_rng(0)
    asked = {"absent": 0, "present": 0}
    right = {"absent": 0, "present": 0}
    for rgb, depth, _, seg, graph in render_scenes(range(12), look="full"):
        seen = [n.category for n in graph.referable]
        asks = [(f"could you hand me the {c.replace('_', ' ')}", None)
                for c in rng.choice([c for c in kinds if c not in seen], 3, replace=False)]
        asks += [(f"please pass me the {n.category.replace('_', ' ')}", n.uid)
                 for n in graph.referable if seen.count(n.category) == 1]
        for text, uid in asks:
            kind = "absent" if uid is None else "present"
            asked[kind] += 1
            try:
                got = perception.run(rgb, depth, text)
            except PerceptionError as err:
                right[kind] += kind == "absent" and str(err).startswith("referred object not "
                                                                        "found")
                continue
            right[kind] += kind == "present" and mask_iou(got.mask, seg == uid) >= 0.5
    assert asked["absent"] == 36 and asked["present"] >= 50, asked
    assert right["absent"] >= 0.8 * asked["absent"], (right, asked)
    assert right["present"] >= 0.7 * asked["present"], (right, asked)


def _bowls_the_mask_half_sees():
    """Two bowls; the network's mask lights only the left one, its category head both."""
    prob = np.zeros((GRID, GRID), np.float32)
    prob[disc(8, 20)] = 0.9
    category = np.zeros((GRID // 2, GRID // 2), np.float32)  # stride 8
    category[disc(4, 10, 2, GRID // 2)] = 0.9
    category[disc(16, 10, 2, GRID // 2)] = 0.8
    return prob, category


def test_candidates_include_the_named_category_s_objects_the_mask_left_out():
    prob, category = _bowls_the_mask_half_sees()
    maps = {"mask": prob, "category": category}
    assert len(S.object_candidates(maps)) == 1  # off: the mask's parts only
    parts = S.object_candidates(maps, category_threshold=0.3)
    assert len(parts) == 2 and parts[0][20, 8] and parts[1][20, 32]  # the mask's part first
    assert len(S.object_candidates(maps, category_threshold=0.95)) == 1
    feats = S.candidate_features(parts, maps)
    assert np.isfinite(feats).all()  # a part with no mask probability still has a centre
    col = {name: i for i, name in enumerate(S.FEATURES)}
    assert feats[1, col["mean_prob"]] == 0 and feats[1, col["cx"]] > 0.7


def test_the_selector_can_pick_an_object_the_mask_missed_and_outlines_it(fitted):
    sel, _ = fitted
    cfg = get_preset("crog-tiny", input_size=160)
    h, w = 120, 160
    oa = output_affine(letterbox_affine(h, w, cfg.model.input_size)[0], 4)
    prob, category = _bowls_the_mask_half_sees()
    toks = tokenize_with_flags(["pick the rightmost bowl"], 17, warn=False)[0]
    text = sel.encode_text(toks)[0].detach().numpy()
    maps = {"mask": prob, "category": category}
    left = postprocess(maps, oa, (h, w), cfg,
                       selector=sel, selector_input=S.SelectorInput(text)).mask
    assert left.any() and np.nonzero(left)[1].mean() < w / 2  # off: the one part it has
    on = cfg.replace(decode__category_candidates=0.3)
    right = postprocess(maps, oa, (h, w), on,
                        selector=sel, selector_input=S.SelectorInput(text)).mask
    assert right.any() and np.nonzero(right)[1].mean() > w / 2
    assert 0.5 < right.sum() / left.sum() < 2  # the category map's outline, not one cell


def test_category_candidates_is_a_threshold():
    with pytest.raises(ValueError, match="category_candidates"):
        get_preset("crog-tiny", {"decode.category_candidates": 1.5})
    with pytest.raises(ValueError, match="anchor_threshold"):
        get_preset("crog-tiny", {"decode.anchor_threshold": 0.0})
    # a checkpoint written before the field existed reads what its selector was fitted on
    assert get_preset("crog-cpu").decode.anchor_threshold == 0.5


def _two_bowls_beside_a_cup():
    """An anchor (the cup) in the middle, a bowl on either side of it."""
    prob = np.zeros((GRID, GRID), np.float32)
    prob[disc(8, 20)] = 0.6
    prob[disc(32, 20)] = 0.7
    anchor = np.zeros((GRID // 2, GRID // 2), np.float32)
    anchor[disc(10, 10, 2, GRID // 2)] = 0.9
    return prob, anchor


def test_direction_features_say_which_candidate_lies_the_named_way_from_the_anchor():
    prob, anchor = _two_bowls_beside_a_cup()
    maps = {"mask": prob, "anchor": anchor}
    parts = S.object_candidates(maps)
    col = {name: i for i, name in enumerate(S.FEATURES)}
    left_first = [p[20, 8] for p in parts]
    assert sorted(left_first) == [False, True]
    f = S.candidate_features(parts, maps, relation=Relation("the bowl", "left"))
    left, right = (0, 1) if left_first[0] else (1, 0)
    assert f[left, col["direction_found"]] == f[right, col["direction_found"]] == 1
    assert f[left, col["direction_in_sector"]] == 1 and f[right, col["direction_in_sector"]] == 0
    assert f[left, col["direction_cos"]] > 0.9 and f[right, col["direction_cos"]] < -0.9
    behind = S.candidate_features(parts, maps, relation=Relation("the bowl", "behind"))
    assert not behind[:, col["direction_in_sector"]].any()  # both lie beside it, not behind
    for kind in (None, "on", "near"):  # no direction to judge
        none = S.candidate_features(parts, maps,
                                    relation=kind and Relation("the bowl", kind))
        assert not none[:, [col[c] for c in S.FEATURES if c.startswith("direction")]].any()


def test_the_target_phrase_s_objects_join_the_candidates_and_outline_a_pick():
    prob = np.zeros((GRID, GRID), np.float32)
    prob[disc(8, 20)] = 0.9  # the whole sentence lit the wrong peach
    phrase = np.zeros((GRID, GRID), np.float32)
    phrase[disc(8, 20)] = 0.8
    phrase[disc(32, 20)] = 0.9  # "... the peach" alone lights both
    maps = {"mask": prob, S.PHRASE_MAP: phrase}
    parts = S.object_candidates(maps)
    assert len(parts) == 2 and parts[1][20, 32]  # the covered one is not offered twice
    col = {name: i for i, name in enumerate(S.FEATURES)}
    f = S.candidate_features(parts, maps)
    assert (f[:, col["phrase_found"]] == 1).all() and f[1, col["phrase_mean"]] > 0.85
    assert not S.candidate_features(parts, {"mask": prob})[:, col["phrase_found"]].any()

    class PickSecond(torch.nn.Module):  # a stand-in selector that wants the second part
        @staticmethod
        def weights(text, feats):
            return np.array([0.1, 0.9], np.float32)

    sel = S.select_object(maps, PickSecond(), S.SelectorInput(np.zeros(4, np.float32)),
                          get_preset("crog-tiny").decode)
    picked = sel.prob > 0.35
    assert picked[20, 32] and not picked[20, 8]
    assert 0.7 < picked.sum() / disc(32, 20).sum() < 1.5  # the phrase mask's outline


def test_a_selector_reads_the_features_it_was_fitted_on():
    sel = S.ObjectSelector(50, 8, 16, features=S.FEATURES_V1)
    feats = torch.rand(2, 3, S.NUM_FEATURES)
    text = sel.encode_text(torch.ones(2, 4, dtype=torch.long))
    changed = feats.clone()
    changed[..., S.FEATURES.index("phrase_mean")] = 5.0  # a feature it does not know
    valid = torch.ones(2, 3, dtype=torch.bool)
    torch.testing.assert_close(sel(text, feats, valid), sel(text, changed, valid))
    with pytest.raises(ValueError, match="unknown features"):
        S.ObjectSelector(50, 8, 16, features=("mean_prob", "sparkle"))


def test_old_checkpoints_load_their_selector_with_the_old_features(tmp_path):
    from crog_ros.model.checkpoint import load_checkpoint, selector_from_checkpoint

    cfg = get_preset("crog-tiny")
    torch.manual_seed(0)
    old = S.ObjectSelector(cfg.model.vocab_size, cfg.model.selector_embed,
                           cfg.model.selector_hidden, features=S.FEATURES_V1)
    path = save_checkpoint(tmp_path / "old.pt", CROG(cfg), cfg, selector=old)
    raw = torch.load(path, weights_only=True)
    del raw["selector_features"]  # as written before the field existed
    torch.save(raw, path)
    loaded = selector_from_checkpoint(load_checkpoint(path))
    assert loaded.features == S.FEATURES_V1


def test_the_fit_can_shuffle_the_network_s_confidence_among_candidates():
    from crog_ros.model.fit_selector import _shuffled_confidence

    data = dataset(40, seed=3)
    idx = np.arange(40)
    cols = [S.FEATURES.index(f) for f in S.CONFIDENCE_FEATURES]
    rng = np.random.default_rng(0)
    same = _shuffled_confidence(data, idx, cols, 0.0, rng)
    np.testing.assert_array_equal(same, data["feats"])
    mixed = _shuffled_confidence(data, idx, cols, 1.0, rng)
    rest = [c for c in range(S.NUM_FEATURES) if c not in cols]
    np.testing.assert_array_equal(mixed[..., rest], data["feats"][..., rest])
    assert not np.array_equal(mixed[..., cols], data["feats"][..., cols])
    for i in idx:  # each expression keeps its own values, in another order
        v = data["valid"][i]
        assert sorted(mixed[i, v, cols[0]]) == sorted(data["feats"][i, v, cols[0]])


def test_the_shipped_predictor_reads_a_relation_s_target_phrase_alone_and_only_then():
    from crog_ros.model.fake import fake_samples
    from crog_ros.model.predictor import Predictor

    pred = Predictor.load(num_threads=2)
    assert pred.cfg.decode.phrase_candidates and "phrase_mean" in pred.selector.features
    rgb = fake_samples(1, (120, 160), seed=3)[0]["img"]
    related, _ = pred.raw_maps(rgb, "could you hand me the mug to the, um, left of the bowl")
    assert related["selector_input"].relation.target == "could you hand me the mug"
    alone, _ = pred.raw_maps(rgb, "could you hand me the mug")
    np.testing.assert_allclose(related[S.PHRASE_MAP], alone["mask"], atol=1e-5)
    for text in ("could you hand me the mug", "pick the red box on the left"):
        maps, _ = pred.raw_maps(rgb, text)
        assert S.PHRASE_MAP not in maps and maps["selector_input"].relation is None
