"""The CLIP BPE tokenizer must give OpenAI's ids exactly."""
import importlib.util
import sys
import warnings

import pytest
import torch

from crog_ros.model import tokenizer as T


@pytest.fixture(scope="module")
def reference():
    """OpenAI's simple_tokenizer loaded from its file, without importing the clip package."""
    path = T.find_vocab_file().parent / "simple_tokenizer.py"
    spec = importlib.util.spec_from_file_location("_openai_simple_tokenizer", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.SimpleTokenizer(str(T.find_vocab_file()))


def test_vocab_file_found_without_importing_clip():
    assert T.find_vocab_file().name == "bpe_simple_vocab_16e6.txt.gz"
    assert "clip" not in sys.modules and "torchvision" not in sys.modules


def test_known_ids():
    ids = T.tokenize("a photo of a cat", context_length=10)
    assert ids.dtype == torch.long and ids.shape == (1, 10)
    assert ids[0, :7].tolist() == [49406, 320, 1125, 539, 320, 2368, 49407]
    assert ids[0, 7:].tolist() == [0, 0, 0]
    tok = T.get_tokenizer()
    assert len(tok.encoder) == T.VOCAB_SIZE == 49408
    assert tok.sot_id == T.SOT_ID and tok.eot_id == T.EOT_ID


CASES = [
    "Pick the LEFTMOST bowl!!",
    "the coca-cola can's   behind\tthe  apple",
    "naïve café 123 &amp; ümlaut 日本語 🍎",
    "don't you'll we're they've I'm he'd",
    "grasp the red cereal box to the rear left of the rightmost mug.",
    "x" * 40,
    "<|startoftext|> tricky <|endoftext|>",
    "",
    "&lt;b&gt;html&lt;/b&gt;  and\n\nnewlines",
]


@pytest.mark.parametrize("text", CASES)
def test_matches_openai(reference, text):
    tok = T.get_tokenizer()
    assert tok.encode(text) == reference.encode(text)


def test_decode_roundtrip():
    tok = T.get_tokenizer()
    assert tok.decode(tok.encode("pick the blue mug")).strip() == "pick the blue mug"


def test_truncation_keeps_eot_and_warns():
    text = "pick the small red apple to the left of the big green bowl near the edge"
    with pytest.warns(T.TruncationWarning):
        ids, flags = T.tokenize_with_flags([text, "a cat"], context_length=8)
    assert flags == [True, False]
    assert ids[0, -1].item() == T.EOT_ID and (ids[0] != 0).all()
    assert ids[1].tolist()[:4] == [49406, 320, 2368, 49407]
    with pytest.raises(RuntimeError):
        T.tokenize(text, context_length=8, truncate=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        T.tokenize("short", context_length=8)
