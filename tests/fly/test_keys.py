"""The operator's keys → actions (pure)."""

from showctl.runtime.fly import OperatorAction
from showctl.ui.keys import KeyInterpreter, ScriptedKeys

NAMES = [f"d{i:02d}" for i in range(12)]


def feed(keys, ki=None):
    ki = ki or KeyInterpreter(NAMES)
    out = []
    for ch in keys:
        out += ki.feed(ch)
    return out, ki


def test_all_drone_keys():
    assert feed("h")[0] == [OperatorAction("hold")]
    assert feed("r")[0] == [OperatorAction("resume")]
    assert feed("l")[0] == [OperatorAction("land")]
    assert feed("q")[0] == [OperatorAction("quit")]
    assert feed("\x03")[0] == [OperatorAction("quit")]


def test_digits_select_one_drone_then_the_selection_clears():
    acts, _ = feed("3h")
    assert acts == [OperatorAction("hold", (3,))]
    acts, _ = feed("11lh")
    assert acts == [OperatorAction("land", (11,)), OperatorAction("hold")]
    acts, _ = feed("99h")  # no such drone: applies to all, never to a wrong one
    assert acts == [OperatorAction("hold")]
    acts, _ = feed("4\x1bh")
    assert acts == [OperatorAction("hold")]


def test_stop_needs_a_confirmation():
    acts, ki = feed("!")
    assert acts == [] and "confirm" in ki.prompt
    assert feed("!!")[0] == [OperatorAction("stop")]
    assert feed("!y")[0] == [OperatorAction("stop")]
    assert feed("2!y")[0] == [OperatorAction("stop", (2,))]
    acts, ki = feed("!x")
    assert acts == [] and "cancelled" in ki.prompt
    assert feed("!h")[0] == []  # the key that cancels does nothing else
    assert feed("!q")[0] == [OperatorAction("quit")]  # ...except quit, which always lands


def test_scripted_keys_play_at_show_times():
    src = ScriptedKeys([(2.0, "r"), (1.0, "h")])
    assert src.poll(0.5) == []
    assert src.poll(1.0) == ["h"]
    assert src.poll(5.0) == ["r"]
    assert src.done


def test_action_json_round_trip():
    a = OperatorAction("land", (1, 4))
    assert OperatorAction.from_json_dict(a.to_json_dict()) == a
    assert OperatorAction.from_json_dict({"kind": "hold", "drones": None}) == OperatorAction("hold")
