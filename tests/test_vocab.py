"""The training vocabulary judges words whole: a word seen only as a piece of another word is
unknown (the "um" of "capsicum")."""
import torch

from crog_ros.model.tokenizer import tokenize
from crog_ros.model.vocab import UNK_ID, Vocabulary, split_words

L = 16


def test_words_split_at_word_final_pieces():
    row = tokenize(["the capsicum"], L)[0].tolist()
    words = split_words(row)
    assert len(words) == 4  # SOT, "the", "capsicum" ("cap" "sic" "um</w>"), EOT
    assert len(words[2]) == 3


def test_a_piece_known_only_inside_another_word_is_unknown_on_its_own():
    vocab = Vocabulary.from_tokens(tokenize(["pick the capsicum", "pick the apple"], L))
    um = tokenize(["um pick the apple"], L)
    assert vocab.unknown_words(um) == 1
    assert vocab.map(um)[0, 1].item() == UNK_ID and vocab.map(um)[0, 2] == um[0, 2]
    same = tokenize(["pick the capsicum"], L)
    assert torch.equal(vocab.map(same), same)  # a training word keeps all its pieces


def test_unknown_words_become_one_unknown_token_each():
    vocab = Vocabulary.from_tokens(tokenize(["pick the apple"], L))
    odd = tokenize(["um hmm pick the apple jarvis"], L)
    mapped = vocab.map(odd)
    assert vocab.unknown_words(odd) == 2  # "um hmm" is one run, "jarvis" the other
    assert int((mapped == UNK_ID).sum()) == 2


def test_a_vocabulary_without_recorded_words_judges_each_token():
    """Checkpoints that recorded only token ids keep their old behaviour."""
    trained = Vocabulary.from_tokens(tokenize(["pick the capsicum"], L))
    ids_only = Vocabulary(trained.to_list())
    um = tokenize(["um pick the capsicum"], L)
    assert ids_only.words is None and ids_only.unknown_words(um) == 0
    assert trained.unknown_words(um) == 1
    assert Vocabulary(trained.to_list(), trained.words_list()).words == trained.words


def test_shipped_model_ignores_a_hesitation_it_knows_only_as_a_piece():
    """"um" is the last piece of "capsicum" in the training set. Without whole-word judging the
    shipped model (session 15) found the object for "Um, the <object>, I guess." in 19 of 36 of
    my own cases and 35 of 36 for "pick the <object>"; on these scenes it must find the same
    objects with the hesitation as without."""
    from scenes import render_scenes

    from crog_ros.metrics import mask_iou
    from crog_ros.model.predictor import Predictor

    pred = Predictor.load(num_threads=2)
    assert pred.vocabulary is not None and pred.vocabulary.words
    assert pred.vocabulary.unknown_words(tokenize(["um"], L)) == 1
    found = {"plain": 0, "um": 0}
    n = 0
    for rgb, _, _, seg, graph in render_scenes(range(300, 302), look="full"):
        cats = [node.category for node in graph.referable]
        for node in graph.referable:
            if cats.count(node.category) != 1:
                continue
            name = f"{node.color_names[0]} {node.category_names[0]}" if node.color_names \
                else node.category_names[0]
            n += 1
            for key, text in (("plain", f"pick the {name}"), ("um", f"Um, the {name}, I guess.")):
                found[key] += mask_iou(pred.predict(rgb, text).mask, seg == node.uid) >= 0.5
    assert n >= 8 and found["plain"] >= n - 1, (n, found)
    assert found["um"] >= found["plain"] - 1, found
