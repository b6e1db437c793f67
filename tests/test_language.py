"""Query -> label matching (the offline ``labels`` language mode)."""

from __future__ import annotations

import pytest

from pogs_bt.perception.language import NoMatch, normalise, resolve

LABELS = ["clothes iron", "shoe", "shoe rack", "jigsaw", "drill", "shelf", "platform"]

PHRASINGS = [
    ("the clothes iron", "clothes iron"),
    ("iron", "clothes iron"),
    ("Clothes-Iron!", "clothes iron"),
    ("pick up the iron please", "clothes iron"),
    ("a shoe rack", "shoe rack"),
    ("the shoe", "shoe"),
    ("shoes", "shoe"),
    ("shoe racks", "shoe rack"),
    ("jig saw", "jigsaw"),
    ("the jigsaw", "jigsaw"),
    ("drill", "drill"),
    ("the power drill", "drill"),
    ("the shelves", "shelf"),
    ("clothes irn", "clothes iron"),
    ("marker platform", "platform"),
]


@pytest.mark.parametrize("query,label", PHRASINGS)
def test_phrasings_resolve_to_the_right_label(query, label):
    assert resolve(query, LABELS).label == label


def test_accuracy_over_the_phrasings_is_total():
    correct = sum(resolve(q, LABELS).label == lab for q, lab in PHRASINGS)
    assert correct == len(PHRASINGS)


def test_no_match_lists_the_known_objects():
    with pytest.raises(NoMatch, match="known objects: clothes iron, drill"):
        resolve("banana", LABELS)


def test_normalise_drops_articles_and_plurals():
    assert normalise("The Shoes, please") == ["shoe"]
