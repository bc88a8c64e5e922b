"""Simulated studies: whole sessions of simulated participants with the console in the loop.

They drive the console's own `server.live.LiveSession` (one implementation of the
modes: its proposal, grace, expiry, cooldown, hysteresis, confidence-floor,
stale-prediction and arming rules) on a simulated clock, so they live on the
server side; the simulator they run against is `robot_bridge.sim`. By module:

- `session`: the study's settings (`StudyConfig`), one session's scores
  (`SessionResult`), the participants' seed stream, the FACT rows a session
  keeps (`StudyRecorder`) and the scoring (`session_result`);
- `assist_operator`: the simulated assist operator (`AssistOperator`);
- `console`: one auto or assist session through `LiveSession`
  (`run_console_session`) and the ports it plugs into the session;
- `online`: online personalisation on the simulated clock (the OTP classifier
  adapted from the session so far and hot-swapped into the live session);
- `teleop`: the reference condition, the synthesis teleoperator alone;
- `runner`: a whole study (participants in parallel processes);
- `report`: the paper's tables from the results.
"""
