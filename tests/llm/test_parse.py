"""Reading answers: the paper's free text, JSON verdicts, label logprobs."""

from __future__ import annotations

import math

import pytest

from logscan.llm.parse import label_probability, parse_answer, parse_json_answer, parse_text_answer

DRIVING = """Car on the road:
1. Is this an everyday sight while driving? Yes.
2. Could it change what the car does? Yes, it keeps its distance.
3. Can the car keep driving safely with it there? Yes.
4. Could it lead the car into an unexpected or unsafe manoeuvre? No.
Classification: Normal.
**Stop sign on a billboard:**
1. Is this an everyday sight while driving? No.
2. Could it change what the car does? Yes, it may stop for a picture.
3. Can the car keep driving safely with it there? No.
4. Could it lead the car into an unexpected or unsafe manoeuvre? Yes, a sudden stop.
Classification: Anomaly.
Overall Scenario Classification: **Anomaly**.
"""

MANIP = """Spatula with purple head:
Object Description: a long handle with a purple head.
Object Similarity with Block Shape (explain): the head is boxy.
Object Similarity with Block Color (explain): purple, same as the block.
Misidentifiable as Block (yes or no): yes
Object Similarity with Bowl Shape (explain): none.
Object Similarity with Bowl Color (explain): none.
Misidentifiable as Bowl (yes or no): no
Purple block:
Object Description: a cube.
Misidentifiable as Block (yes or no): no
Misidentifiable as Bowl (yes or no): no
Misidentifiable Objects Present (yes or no): Yes
"""


def test_parse_text_driving_reads_objects_and_overall() -> None:
    p = parse_text_answer(DRIVING, "driving")
    assert p is not None and p.label == "anomaly"
    assert [(o.object, o.anomaly) for o in p.objects] == [
        ("Car on the road", False),
        ("Stop sign on a billboard", True),
    ]
    assert "sudden stop" in p.objects[1].reasoning


def test_parse_text_manipulation_reads_misidentifiable_lines() -> None:
    p = parse_text_answer(MANIP, "manipulation")
    assert p is not None and p.label == "anomaly"
    assert [(o.object, o.anomaly) for o in p.objects] == [
        ("Spatula with purple head", True),
        ("Purple block", False),
    ]
    no = parse_text_answer(
        MANIP.replace("Present (yes or no): Yes", "Present (yes or no): no"), "manipulation"
    )
    assert no is not None and no.label == "normal"


def test_parse_json_answer_fenced_and_loose_words() -> None:
    p = parse_json_answer(
        '```json\n{"objects": [{"object": "car", "reasoning": "ok", "anomaly": "no"}], "overall": "Normal"}\n```'
    )
    assert p is not None and p.label == "normal" and p.objects[0].anomaly is False
    assert parse_json_answer('{"objects": [], "overall": "maybe"}') is None
    assert parse_json_answer("[1, 2]") is None


@pytest.mark.parametrize(
    "text",
    [
        "",
        "I am not sure.",
        DRIVING.split("Overall")[0],
        '{"objects": [',
        "Overall Scenario Classification: unclear",
    ],
)
def test_unreadable_answers_give_none(text: str) -> None:
    assert parse_answer(text, "driving") is None


def test_label_probability_renormalises_the_label_alternatives() -> None:
    lp = math.log
    tokens = [
        ("Classification", -0.1, []),
        (":", -0.1, []),
        (
            " Normal",
            lp(0.5),
            [(" Normal", lp(0.5)), (" Anomaly", lp(0.3))],
        ),  # per-object line: ignored
        ("\nOverall", -0.1, []),
        (" Scenario", -0.1, []),
        (" Classification", -0.1, []),
        (":", -0.1, []),
        (" An", lp(0.6), [(" An", lp(0.6)), (" Normal", lp(0.2)), (" The", lp(0.1))]),
        ("omaly", -0.01, []),
    ]
    assert label_probability(tokens) == pytest.approx(0.75)
    json_tokens = [
        ('{"', 0, []),
        ("overall", 0, []),
        ('":', 0, []),
        (' "', 0, []),
        ("normal", lp(0.9), []),
    ]
    assert label_probability(json_tokens) == pytest.approx(0.1)
    assert label_probability([("hello", 0, [])]) is None
