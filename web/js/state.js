// The page's model of the server: every WebSocket message goes through `applyMessage`.
//
// No DOM here, so the same module serves the operator and the observer page. Message
// shapes are the `ServerMessage`s of server/api_models.py (docs/API.md). A `snapshot`
// (sent on every reconnect) replaces everything, so a page that lost its connection
// recovers its whole state from the next snapshot.

const MAX_LIST = 200; // decisions and commands kept for display
const MAX_PHASES = 400; // phase changes kept for the current episode's timeline

export function createState() {
  return {
    role: null,
    clientId: null,
    config: null,
    robots: new Map(), // robot_id -> RobotView
    sessions: new Map(), // session id -> SessionView
    episodes: new Map(), // "sid:n" -> EpisodeView
    annotations: new Map(), // "sid:n" -> AnnotationView (latest revision)
    predictions: new Map(), // robot_id -> {classifier name -> ClassifierView, at}
    otpEstimate: new Map(), // robot_id -> {probabilities, at}
    poses: new Map(), // robot_id -> PoseMsg
    proposals: new Map(), // proposal id -> ProposalView (newest status)
    phases: new Map(), // robot_id -> {episode, items: [{t, status}]}
    decisions: [],
    decisionOf: new Map(), // proposal id -> the decision that resolved it (approve, change_otp, auto_execute, ...)
    refusals: new Map(), // robot_id -> {command, at}: the robot's newest refusal of a command
    commands: [],
    lastSeq: 0,
    seqGaps: 0,
    lastMessageAt: 0,
    snapshots: 0,
  };
}

export const episodeKey = (sessionId, number) => `${sessionId}:${number}`;

function remember(list, item, max = MAX_LIST) {
  list.unshift(item);
  if (list.length > max) list.length = max;
}

function putEpisode(state, episode) {
  const key = episodeKey(episode.session_id, episode.number);
  state.episodes.set(key, episode);
  if (episode.annotation) state.annotations.set(key, episode.annotation);
}

function putAnnotation(state, annotation) {
  const key = episodeKey(annotation.session_id, annotation.episode);
  const known = state.annotations.get(key);
  if (!known || known.revision <= annotation.revision) state.annotations.set(key, annotation);
}

function putRobot(state, robot, previous = state.robots.get(robot.robot_id)) {
  if (!robot.proposal && previous && previous.proposal) {
    // The server clears a resolved proposal; the card keeps showing how it ended.
    const last = state.proposals.get(previous.proposal.id) || previous.proposal;
    if (last.status !== "pending") robot.proposal = last;
  }
  state.robots.set(robot.robot_id, robot);
  if (robot.proposal) state.proposals.set(robot.proposal.id, robot.proposal);
  if (robot.state) trackPhase(state, robot.robot_id, robot.state);
}

// The timeline of the robot's current episode, numbered and timed as the server records it: the newest
// episode of the robot's session (FACT numbering: before the first start, episode 0) and session time on the
// server's clock, so it matches the episode list and the study record.
function trackPhase(state, robotId, robotState) {
  const robot = state.robots.get(robotId);
  const session = robot && robot.session_id != null ? state.sessions.get(robot.session_id) : null;
  const episode = session ? latestEpisode(state, session.id) : null;
  const key = session ? episodeKey(session.id, episode ? episode.number : 0) : null;
  const t = session ? Math.max(0, robotState.received_at - session.started_at) : robotState.t;
  let track = state.phases.get(robotId);
  if (!track || track.key !== key) {
    // The phase under way when the episode began is its first segment, from the episode's start.
    const last = track && track.items[track.items.length - 1];
    const start = episode ? episode.start_time_s : t;
    track = { key, episode: session ? (episode ? episode.number : 0) : null, items: last ? [{ ...last, t: start }] : [] };
    state.phases.set(robotId, track);
  }
  const last = track.items[track.items.length - 1];
  if (!last || last.status !== robotState.status || last.primitive !== robotState.primitive) {
    track.items.push({ t, status: robotState.status, primitive: robotState.primitive });
    if (track.items.length > MAX_PHASES) track.items.shift();
  }
  track.now = t;
}

export function latestEpisode(state, sessionId) {
  let latest = null;
  for (const e of state.episodes.values()) if (e.session_id === sessionId && (!latest || e.number > latest.number)) latest = e;
  return latest;
}

function applySnapshot(state, msg) {
  state.role = msg.role;
  state.clientId = msg.client_id;
  state.config = msg.config;
  const before = new Map(state.robots); // a reconnect keeps the card's last outcome (the server has cleared it)
  state.robots.clear();
  state.sessions.clear();
  state.episodes.clear();
  state.annotations.clear();
  state.proposals.clear();
  for (const robot of msg.robots) putRobot(state, robot, before.get(robot.robot_id));
  for (const session of msg.sessions) state.sessions.set(session.id, session);
  for (const episode of msg.episodes) putEpisode(state, episode);
  for (const annotation of msg.annotations) putAnnotation(state, annotation);
  state.snapshots += 1;
}

// Apply one server message; returns its type (what changed) for the renderers.
export function applyMessage(state, msg) {
  if (typeof msg.seq === "number") {
    if (msg.type === "snapshot") state.lastSeq = msg.seq;
    else if (state.lastSeq && msg.seq > state.lastSeq + 1) state.seqGaps += msg.seq - state.lastSeq - 1;
    state.lastSeq = Math.max(state.lastSeq, msg.seq);
  }
  state.lastMessageAt = Date.now();
  switch (msg.type) {
    case "snapshot":
      applySnapshot(state, msg);
      break;
    case "robot":
      putRobot(state, msg.robot);
      break;
    case "robot_state": {
      const robot = state.robots.get(msg.robot_id);
      if (robot) robot.state = msg.state;
      trackPhase(state, msg.robot_id, msg.state);
      break;
    }
    case "pose":
      state.poses.set(msg.robot_id, msg);
      break;
    case "prediction": {
      const p = msg.prediction;
      const entry = state.predictions.get(p.robot_id) || { classifiers: {}, at: 0 };
      for (const c of p.classifiers) entry.classifiers[c.name] = { ...c, at: msg.server_time };
      entry.at = msg.server_time;
      entry.decisionPoint = p.decision_point;
      entry.modelVersion = p.model_version;
      state.predictions.set(p.robot_id, entry);
      if (p.otp_probabilities) state.otpEstimate.set(p.robot_id, { probabilities: p.otp_probabilities, at: msg.server_time });
      break;
    }
    case "proposal": {
      const proposal = msg.proposal;
      state.proposals.delete(proposal.id); // re-insert: the Map stays ordered oldest -> newest
      state.proposals.set(proposal.id, proposal);
      if (state.proposals.size > MAX_LIST) state.proposals.delete(state.proposals.keys().next().value);
      const robot = state.robots.get(proposal.robot_id);
      // The card shows the newest pending proposal, or the last one with its outcome.
      if (robot && (proposal.status === "pending" || !robot.proposal || robot.proposal.id === proposal.id)) {
        robot.proposal = proposal;
      }
      break;
    }
    case "decision": {
      const d = msg.decision;
      remember(state.decisions, d);
      if (d.proposal_id) {
        state.decisionOf.set(d.proposal_id, d);
        if (state.decisionOf.size > MAX_LIST) state.decisionOf.delete(state.decisionOf.keys().next().value);
      }
      break;
    }
    case "command": {
      const i = state.commands.findIndex((c) => c.command_id === msg.command.command_id);
      if (i >= 0) state.commands[i] = msg.command;
      else remember(state.commands, msg.command);
      const robot = state.robots.get(msg.command.robot_id);
      if (robot) robot.last_command = msg.command;
      if (msg.command.acked === false) state.refusals.set(msg.command.robot_id, { command: msg.command, at: msg.server_time });
      break;
    }
    case "episode":
      putEpisode(state, msg.episode);
      break;
    case "annotation":
      putAnnotation(state, msg.annotation);
      break;
    case "session":
      state.sessions.set(msg.session.id, msg.session);
      break;
    default:
      break; // pong and result are handled by the socket and the caller
  }
  return msg.type;
}

// ---- derived views the pages share

export function pendingProposal(state, robotId) {
  const robot = state.robots.get(robotId);
  const proposal = robot && robot.proposal;
  return proposal && proposal.status === "pending" ? proposal : null;
}

// One OTP and one confidence, defined once (docs/UI.md "One OTP, one confidence") and shown the same by
// the proposal card, the Policy panel's OTP row and estimate line:
// - while a proposal with an OTP is pending: the proposal's OTP, with the OTP classifier's probability of it
//   in the frame that triggered the proposal;
// - else the OTP classifier's decision (the majority over its vote window, the smoothed estimate the policy
//   acts on and the 3D view labels), with its newest probability;
// - else the OTP the robot reports.
export function otpView(state, robotId) {
  const entry = state.predictions.get(robotId);
  const c = entry && entry.classifiers.otp;
  const classes = c ? c.classes : ["LEFT", "MIDDLE", "RIGHT"];
  const proposal = pendingProposal(state, robotId);
  if (proposal && proposal.otp) {
    const probs = proposal.probabilities && proposal.probabilities.otp;
    const i = classes.indexOf(proposal.otp);
    return { otp: proposal.otp, p: probs && i >= 0 ? probs[i] : null, source: "proposal" };
  }
  if (c && c.decision) return { otp: c.decision, p: c.probabilities[classes.indexOf(c.decision)], source: "policy" };
  const robot = state.robots.get(robotId);
  if (robot && robot.state && robot.state.otp) return { otp: robot.state.otp, p: null, source: "robot" };
  return null;
}

// How a resolved proposal ended, as the card shows it: what the robot was told to do, not what was proposed.
// `approvedOtp`: the OTP this page approved it with, until the decision message arrives.
export function proposalOutcome(state, proposal, approvedOtp = null) {
  if (!proposal || proposal.status === "pending") return null;
  const d = state.decisionOf.get(proposal.id);
  const auto = (d && d.action === "auto_execute") || (!d && proposal.mode === "auto" && proposal.status === "approved");
  if (auto) return { status: "auto-executed", otp: (d && d.executed_otp) || proposal.otp };
  if (proposal.status === "approved") {
    const otp = d ? d.executed_otp : approvedOtp || proposal.otp;
    return { status: otp && otp !== proposal.otp ? `approved as ${otp}` : "approved", otp };
  }
  return { status: proposal.status, otp: proposal.otp };
}

export function sessionOfRobot(state, robotId) {
  const robot = state.robots.get(robotId);
  if (robot && robot.session_id != null && state.sessions.has(robot.session_id)) return state.sessions.get(robot.session_id);
  for (const session of state.sessions.values()) if (session.robot_id === robotId && session.ended_at == null) return session;
  return null;
}

export function episodesOfSession(state, sessionId) {
  const list = [];
  for (const episode of state.episodes.values()) if (episode.session_id === sessionId) list.push(episode);
  return list.sort((a, b) => b.number - a.number); // newest first
}

export function annotationOf(state, sessionId, number) {
  return state.annotations.get(episodeKey(sessionId, number)) || null;
}

// Session time (s) now, from the session's start on the server clock.
export function sessionTime(session, serverNow) {
  return session ? Math.max(0, serverNow - session.started_at) : 0;
}
