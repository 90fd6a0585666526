"""The experimental language prior (model.language_prior): a frozen sentence encoder's vector
of the instruction added to the network's sentence state."""
import numpy as np
import pytest
import torch

from crog_ros.model.crog import CROG
from crog_ros.model.language_prior import SentenceVectors, prior_for
from crog_ros.model.presets import get_preset
from crog_ros.model.sentence_encoder import default_encoder_dir
from crog_ros.model.tokenizer import tokenize

pytestmark = pytest.mark.skipif(default_encoder_dir() is None,
                                reason="the sentence encoder package is not installed")

SENTENCES = ["pick the red mug", "could you grab the cup behind the bowl please"]


def _networks():
    torch.manual_seed(0)
    plain = CROG(get_preset("crog-tiny")).eval()
    torch.manual_seed(0)
    with_prior = CROG(get_preset("crog-tiny", {"model.language_prior": True})).eval()
    return plain, with_prior


def test_the_prior_starts_as_no_prior_and_then_moves_the_answer():
    plain, net = _networks()
    shared = {k: v for k, v in net.state_dict().items() if not k.startswith("prior.")}
    assert shared.keys() == plain.state_dict().keys()
    assert all(torch.equal(v, plain.state_dict()[k]) for k, v in shared.items())
    toks = tokenize(SENTENCES, net.cfg.model.word_len)
    image = torch.randn(2, 3, 64, 64, generator=torch.Generator().manual_seed(1))
    vectors = prior_for(net, SENTENCES)
    assert vectors.shape == (2, 384) and prior_for(plain, SENTENCES) is None
    with torch.no_grad():
        assert torch.equal(net(image, toks, prior=vectors)["mask"], plain(image, toks)["mask"])
        torch.nn.init.normal_(net.prior.proj.weight, std=0.5)
        moved = net(image, toks, prior=vectors)["mask"]
    assert (moved - plain(image, toks)["mask"]).abs().max() > 1e-3


def test_a_sentence_is_encoded_once_and_paraphrases_lie_close():
    vectors = SentenceVectors()
    a = vectors(["hand me the cup", "pass me the mug", "the stapler on the left"])
    assert vectors(["hand me the cup"]).shape == (1, 384)
    assert len(vectors._cache) == 3
    cos = a @ a.T
    assert cos[0, 1] > cos[0, 2] + 0.2  # the unit vectors of paraphrases are near


def test_without_vectors_it_says_what_is_missing():
    _, net = _networks()
    toks = tokenize(SENTENCES, net.cfg.model.word_len)
    with pytest.raises(ValueError, match="language prior"):
        net(torch.randn(2, 3, 64, 64), toks)


def test_the_selector_stage_collects_candidates_through_the_prior(tmp_path):
    """The recipe's last stage runs the frozen network over the training set: a prior network
    must get its sentence vectors there too, or the recipe fails after the network stage."""
    from crog_ros.model.datasets import open_split
    from crog_ros.model.fake import write_fake_ocid
    from crog_ros.model.fit_selector import collect

    _, net = _networks()
    data = write_fake_ocid(tmp_path / "data", {"train": 3})
    ds = open_split(data, "train", "multiple", net.cfg, cache_dir=tmp_path / "cache",
                    progress=False)
    torch.nn.init.normal_(net.prior.proj.weight, std=0.5)
    with_prior = collect(net, ds, batch_size=2, progress=False)
    torch.nn.init.zeros_(net.prior.proj.weight)
    torch.nn.init.zeros_(net.prior.proj.bias)
    without = collect(net, ds, batch_size=2, progress=False)
    assert with_prior["feats"].shape == (len(ds), *with_prior["feats"].shape[1:])
    assert not np.array_equal(with_prior["feats"], without["feats"])  # the vectors were read
