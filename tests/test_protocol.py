"""Message definitions: the vocabulary's words only, our docs and pprzlink's definitions agree with
them, and format / parse are each other's inverse."""

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from patrol.agents import protocol as P
from patrol.agents.mission import Kind
from patrol.agents.protocol import EVENT, ORDER, STATE, TASK_RESULT, BadMessage, Choice, Integer, Real, Word
from patrol.agents.vocabulary import Event, Order, Phase, Verdict

ROOT = Path(__file__).resolve().parents[1]
PPRZLINK = ROOT.parent / "shared" / "data" / "pprzlink" / "messages.xml"
DOCS = ROOT / "docs" / "messages.md"

DEFINITIONS = [d for d in vars(P).values() if isinstance(d, P.Definition)]
OURS = [d for d in DEFINITIONS if d.name.startswith("PATROL_")]
GROUND = ("FLIGHT_PARAM", "NAV_STATUS", "AP_STATUS", "ENGINE_STATUS", "WAYPOINT_MOVED", "WIND", "NEW_AIRCRAFT",
          "AIRCRAFT_DIE", "JUMP_TO_BLOCK", "MOVE_WAYPOINT", "DL_SETTING", "AIRCRAFTS", "AIRCRAFTS_REQ", "CONFIG",
          "CONFIG_REQ")


# -- the vocabulary's words, and no other ------------------------------------------------------------

def test_words_of_the_vocabulary_come_back_as_its_members():
    e = EVENT.parse(EVENT.format(3, 1, "LOST_AC", "-", 12.5))
    assert e.event is Event.LOST_AC
    o = ORDER.parse(ORDER.format(4, 1, Order.SCAN, "T3", 1, 2, 3, 4, 30.0, 13.0))
    assert o.order is Order.SCAN
    r = TASK_RESULT.parse(TASK_RESULT.format("1", "T3", Kind.SCAN, Verdict.FAIL, 14.0))
    assert (r.kind, r.result) == (Kind.SCAN, Verdict.FAIL) and r.kind is Kind.SCAN
    assert "patrol_payload PATROL_TASK_RESULT 1 T3 scan FAIL 14.000" == TASK_RESULT.format("1", "T3", Kind.SCAN,
                                                                                           "FAIL", 14.0)
    s = STATE.parse(STATE.format(1, Phase.TASK, 0, 0, 0, 0, 0, "EIGHT", "T1", 10, 1, 900, 5))
    assert s.status is Phase.TASK


@pytest.mark.parametrize("line", [
    "patrol_env PATROL_EVENT 1 1 JUMPED - 0.000",
    "patrol_env PATROL_EVENT 1 1 ready - 0.000",  # words are case-sensitive, as on the wire
    "patrol_reactive PATROL_ORDER 1 1 LOOP - 0 0 0 0 0 0.000",
    "patrol_payload PATROL_TASK_RESULT 1 T1 identify MAYBE 3.000",
    "patrol_payload PATROL_TASK_RESULT 1 T1 photograph SUCCESS 3.000",
    "patrol_env PATROL_STATE 1 cruising 0 0 0 0 0 - - 0 1 900 5",
])
def test_a_word_outside_the_vocabulary_is_a_bad_message(line):
    definition = next(d for d in OURS if d.name == line.split()[1])
    with pytest.raises(BadMessage, match="is not one of"):
        definition.parse(line)


def test_formatting_a_word_outside_the_vocabulary_is_refused():
    with pytest.raises(BadMessage, match="order: 'LOOP' is not one of TOFF EIGHT DROP SCAN LAND"):
        ORDER.format(1, 1, "LOOP", "-", 0, 0, 0, 0, 0, 0.0)


# -- our docs ----------------------------------------------------------------------------------------

def _doc_rows() -> list[list[str]]:
    return [[c.strip() for c in line.strip().strip("|").split(" | ")]
            for line in DOCS.read_text().splitlines() if line.startswith("| `PATROL_")]


def test_the_docs_give_every_field_of_our_messages_in_order_with_its_unit_and_what_it_means():
    documented = _doc_rows()
    assert {re.match(r"`(\w+)`", row[0]).group(1) for row in documented} == {d.name for d in OURS}
    rows = {row[0]: row for row in documented}  # a message's own row; variants (of a kind) have more words
    for d in OURS:
        name, sender, fields, meaning = rows[f"`{d.name}`"]
        assert sender == f"`{d.sender}`", d.name
        assert fields == " ".join(f.name + (f" ({f.unit})" if f.unit else "") for f in d.fields), d.name
        assert d.doc and d.doc in meaning, d.name


# -- pprzlink's own definitions ----------------------------------------------------------------------

def _pprzlink_ground() -> dict[str, list[dict[str, str]]]:
    root = ET.parse(PPRZLINK).getroot()
    ground = next(c for c in root.iter("msg_class") if c.get("name") == "ground")
    return {m.get("name"): [f.attrib for f in m.findall("field")] for m in ground.iter("message")}


KINDS = {Word: ("string",), Choice: ("string",), Real: ("float", "double"),
         Integer: ("uint8", "uint16", "uint32", "int8", "int16", "int32")}
READ_AS_REALS = {("NAV_STATUS", "block_time"), ("NAV_STATUS", "stage_time")}
"""pprzlink's uint32 seconds, printed and read here as reals (``%.0f``): the text on the wire is the same
for whole seconds, and a fraction from another server would be read rather than refused."""


@pytest.mark.parametrize("name", GROUND)
def test_ground_messages_have_pprzlinks_fields_in_its_order_with_its_formats_and_units(name):
    theirs = _pprzlink_ground()[name]
    ours = next(d for d in DEFINITIONS if d.name == name)
    assert [f.name for f in ours.fields] == [f["name"] for f in theirs]
    for mine, their in zip(ours.fields, theirs):
        if (name, mine.name) not in READ_AS_REALS:
            assert their["type"] in KINDS[type(mine)], (name, mine.name, their["type"])
        if "format" in their and isinstance(mine, Real):
            assert mine.format == their["format"], (name, mine.name)
        if "unit" in their:
            assert mine.unit == their["unit"], (name, mine.name)


# -- format and parse are each other's inverse -------------------------------------------------------

def _decimals(field: Real) -> int:
    m = re.fullmatch(r"%\.(\d+)f", field.format)
    assert m or field.format == "%f", field.format
    return int(m.group(1)) if m else 6


WORD = st.text(st.characters(blacklist_categories=("Cs",)), min_size=1, max_size=12).filter(
    lambda t: not any(c.isspace() for c in t))


def _values(field):
    if isinstance(field, Real):
        return st.floats(-1e7, 1e7, allow_nan=False)
    if isinstance(field, Integer):
        return st.integers(-2 ** 63, 2 ** 63)
    if isinstance(field, Choice):
        return st.sampled_from(list(field.choices))
    return WORD


@pytest.mark.parametrize("definition", DEFINITIONS, ids=lambda d: d.name)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_format_then_parse_gives_back_the_values(definition, data):
    values = [data.draw(_values(f), label=f.name) for f in definition.fields]
    sender = definition.sender or "someone"
    message = definition.parse(definition.format(*values, sender=sender))
    assert message.sender == sender and message.name == definition.name
    for f, v in zip(definition.fields, values):
        back = message[f.name]
        if isinstance(f, Real):
            assert math.isclose(back, v, rel_tol=1e-12, abs_tol=0.5 * 10 ** -_decimals(f) * (1 + 1e-9)), f.name
        else:
            assert back == v and type(back) is type(v), f.name


@pytest.mark.parametrize("definition", DEFINITIONS, ids=lambda d: d.name)
@settings(max_examples=60, deadline=None)
@given(tokens=st.lists(st.one_of(WORD, st.sampled_from(["nan", "-inf", "1e999", "12.", "-", "1.5", "7", "READY"])),
                       max_size=14))
def test_junk_after_a_messages_name_is_read_or_refused_never_a_crash(definition, tokens):
    try:
        message = definition.parse(" ".join([definition.sender or "someone", definition.name, *tokens]))
    except BadMessage:
        return
    assert len(tokens) == len(definition.fields) and list(message) == [f.name for f in definition.fields]


@pytest.mark.parametrize("definition", DEFINITIONS, ids=lambda d: d.name)
@settings(max_examples=30, deadline=None)
@given(line=st.text(max_size=80))
def test_a_junk_line_is_a_bad_message(definition, line):
    if line.split()[1:2] == [definition.name]:
        return
    with pytest.raises(BadMessage):
        definition.parse(line)


@pytest.mark.parametrize("text", ["٣", "1_000", "١٢.٥", "٣e2", " 7", "0x10", "1,5", "²"])
def test_numbers_are_what_a_c_or_ocaml_agent_prints_and_no_other_script(text):
    """Python's int() and float() read Arabic-Indic digits, underscores and blanks; no agent sends them."""
    with pytest.raises(BadMessage):
        Integer("n").decode(text)
    with pytest.raises(BadMessage):
        Real("x").decode(text)


@pytest.mark.parametrize("text, value", [("12", 12), ("-3", -3), ("+4", 4), ("12.", 12), ("1e3", 1000)])
def test_integers_read_as_printed_also_as_ocamls_integral_floats(text, value):
    assert Integer("n").decode(text) == value


@pytest.mark.parametrize("text, value", [("1.5", 1.5), ("-.5", -0.5), ("12.", 12.0), ("3e-2", 0.03), ("7", 7.0)])
def test_reals_read_as_printed(text, value):
    assert Real("x").decode(text) == value
