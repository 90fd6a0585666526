"""The experimental language prior (model.language_prior): a frozen sentence encoder's vector
of the instruction added to the network's sentence state."""
import pytest
import torch

from crog_ros.model.backends import BackendError, load_network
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


def test_without_vectors_or_through_an_exported_backend_it_says_what_is_missing():
    _, net = _networks()
    toks = tokenize(SENTENCES, net.cfg.model.word_len)
    with pytest.raises(ValueError, match="language prior"):
        net(torch.randn(2, 3, 64, 64), toks)
    with pytest.raises(BackendError, match="language prior"):
        load_network("onnxruntime", net, {"config": net.cfg.to_dict()})
