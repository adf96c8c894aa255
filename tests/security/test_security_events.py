"""Rejected messages become SECURITY events (their own kind, not INFO): kept by the log, listed
by the report among the safety events, with the key, the reason and the counts (issue 20 item 1)."""

from showctl.flightlog import FlightLogWriter, read_log
from showctl.records import EventKind
from showctl.report import analyze
from showctl.runtime.conductor import security_events
from showctl.security.verifier import Alarm


def test_an_alarm_is_a_security_event_the_log_keeps_and_the_report_lists(tmp_path, hop_show):
    alarm = Alarm("showctl/x/conductor/control", "bad signature", 3, 7)
    (ev,) = security_events(2.5, [alarm])
    assert ev.kind == EventKind.SECURITY
    assert ev.data["security"] == {"key": "showctl/x/conductor/control", "reason": "bad signature", "new": 3, "total": 7}
    assert "3 messages on showctl/x/conductor/control rejected by the conductor (bad signature; 7 in all)" in ev.message
    log = tmp_path / "a.mcap"
    with FlightLogWriter(log, hop_show, {}, display_rate_hz=0.0) as w:
        w.write_event(ev)
    back = read_log(log)
    assert [e.kind for e in back.events] == [EventKind.SECURITY]
    assert back.events[0].data["security"]["total"] == 7
    assert [e.kind for e in analyze(back).safety_events] == [EventKind.SECURITY]
