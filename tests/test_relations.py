"""Reading a relation out of an instruction's words (model/relations.py), in my own words."""
import pytest

from crog_ros.model.relations import parse_relation

# words of catalog names, as a checkpoint records them ("can" and "of" among them)
OBJECT_WORDS = {"mug", "bowl", "apple", "sponge", "box", "cereal", "light", "pear", "can",
                "food", "of", "tissues", "banana", "red", "cup"}


@pytest.mark.parametrize("text, target, kind", [
    ("could you hand me the mug that's left of the bowl, thanks",
     "could you hand me the mug", "left"),
    ("Grab the apple behind and to the right of the sponge!", "grab the apple", "rear right"),
    ("the red box which is in front of the banana", "the red box", "front"),
    ("hey robot, the banana sitting on the cereal box", "hey robot the banana", "on"),
    ("pass me the cup just left of the sponge please", "pass me the cup just", "left"),
    ("the apple on the right-hand side of the bowl", "the apple", "right"),
    ("box of tissues next to the mug", "box of tissues", "near"),
    ("can of food to the rear left of the pear", "can of food", "rear left"),
    ("the mug to the, um, left of the bowl", "the mug", "left"),  # a filler inside the phrase
    ("erm the red box uh which is er behind the sponge", "erm the red box uh", "behind"),
])
def test_a_relation_splits_into_the_target_phrase_and_its_kind(text, target, kind):
    rel = parse_relation(text, OBJECT_WORDS)
    assert rel is not None and rel.target == target and rel.kind == kind


@pytest.mark.parametrize("text", [
    "pick the red box on the left",  # a location: no object after "on"
    "remove the light on the table",  # the table is no object
    "put the apple in the basket",  # a destination, not a relation
    "the mug that is red",  # an attribute: "red" is a word of some instance's name
    "can you get the rightmost pear",  # "can" is a carrier here, not the object
    "the bowl",
    "left of the bowl",  # nothing named before the relation
    "",
])
def test_instructions_without_a_relation_to_another_object_give_none(text):
    assert parse_relation(text, OBJECT_WORDS) is None
