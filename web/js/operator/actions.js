// Every operator action, as the REST call docs/API.md gives for it. Results are reported through
// `notify(text, kind)` (a toast), refusals through `refuse(text)` (the persistent notice near the controls);
// the new state arrives on the WebSocket.

import { api } from "../api.js";
import { LABELS } from "../dom.js";

// The server's words for "nothing to veto" said plainly.
function refusalText(what, detail) {
  if (/nothing to veto/.test(detail)) return "Nothing to veto: no proposal is open and nothing is moving";
  return `${what} refused by the server: ${detail}`;
}

export function createActions(ctx, notify, refuse) {
  const robotPath = () => `/api/robots/${encodeURIComponent(ctx.robotId)}`;

  // `what`: the action as a noun for a refusal ("Veto", "Manual Storage exchange").
  async function run(label, call, { what = label } = {}) {
    const sentAt = Date.now() / 1000;
    try {
      const result = await call();
      notify(label, "info");
      refuse(null, sentAt); // accepted: a refusal from before it no longer describes the situation
      return result;
    } catch (err) {
      refuse(refusalText(what, err.detail || err.message));
      return null;
    }
  }

  return {
    approve(proposal, otp) {
      const body = otp && otp !== proposal.otp ? { otp } : {};
      const what = `${LABELS.primitive[proposal.primitive] || proposal.primitive}${otp || proposal.otp ? " → " + (otp || proposal.otp) : ""}`;
      ctx.approvedOtp.set(proposal.id, otp || proposal.otp);
      return run(`Approved ${what}`, () => api("POST", `/api/proposals/${encodeURIComponent(proposal.id)}/approve`, body), { what: `Approve ${what}` });
    },
    reject(proposal) {
      return run("Rejected (not now)", () => api("POST", `/api/proposals/${encodeURIComponent(proposal.id)}/reject`), { what: "Reject" });
    },
    veto() {
      return run("Vetoed", () => api("POST", `${robotPath()}/veto`), { what: "Veto" });
    },
    control(control) {
      const name = control.charAt(0) + control.slice(1).toLowerCase();
      return run(name, () => api("POST", `${robotPath()}/control`, { control }), { what: name });
    },
    manual(primitive, otp) {
      const needsOtp = primitive === "APPROACH" || primitive === "REACH";
      const body = needsOtp ? { primitive, otp } : { primitive };
      const what = `Manual ${LABELS.primitive[primitive]}${needsOtp ? " → " + otp : ""}`;
      return run(what, () => api("POST", `${robotPath()}/primitive`, body), { what });
    },
    async estop() {
      // No lease needed and no confirmation: it must work from any operator tab at once.
      // Resolves to null when sent, else to the reason it was not (the page says so loudly).
      try {
        await api("POST", `${robotPath()}/estop`);
        return null;
      } catch (err) {
        return err.detail || err.message;
      }
    },
    estopReset() {
      return run("E-stop reset", () => api("POST", `${robotPath()}/estop/reset`));
    },
    setMode(mode) {
      return run(`Mode: ${mode}`, () => api("PUT", `${robotPath()}/mode`, { mode }));
    },
    arm(armed) {
      return run(armed ? "Auto armed" : "Auto disarmed", () => api(armed ? "POST" : "DELETE", `${robotPath()}/arm`));
    },
    takeLease(takeOver) {
      return run(takeOver ? "You took control" : "You have control", () => api("POST", `${robotPath()}/lease`, { take_over: takeOver }));
    },
    startSession(participantCode, condition) {
      return run(`Session started for ${participantCode}`, () =>
        api("POST", "/api/sessions", { participant_code: participantCode, condition, robot_id: ctx.robotId }),
      );
    },
    setStage(sessionId, name) {
      return run(`Stage: ${name}`, () => api("POST", `/api/sessions/${sessionId}/stage`, { name }));
    },
    endSession(sessionId) {
      return run("Session ended", () => api("POST", `/api/sessions/${sessionId}/end`));
    },
  };
}
