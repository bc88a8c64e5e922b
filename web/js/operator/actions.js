// Every operator action, as the REST call docs/API.md gives for it. Results and refusals
// are reported through `notify(text, kind)`; the new state arrives on the WebSocket.

import { api } from "../api.js";
import { LABELS } from "../dom.js";

export function createActions(ctx, notify) {
  const robotPath = () => `/api/robots/${encodeURIComponent(ctx.robotId)}`;

  async function run(label, call, { quiet = false } = {}) {
    try {
      const result = await call();
      if (!quiet) notify(label, "info");
      return result;
    } catch (err) {
      notify(`${label} refused: ${err.detail || err.message}`, "error");
      return null;
    }
  }

  return {
    approve(proposal, otp) {
      const body = otp && otp !== proposal.otp ? { otp } : {};
      const what = `${LABELS.primitive[proposal.primitive] || proposal.primitive}${otp || proposal.otp ? " → " + (otp || proposal.otp) : ""}`;
      return run(`Approved ${what}`, () => api("POST", `/api/proposals/${encodeURIComponent(proposal.id)}/approve`, body));
    },
    reject(proposal) {
      return run("Rejected (not now)", () => api("POST", `/api/proposals/${encodeURIComponent(proposal.id)}/reject`));
    },
    veto() {
      return run("Vetoed", () => api("POST", `${robotPath()}/veto`));
    },
    control(control) {
      return run(control.charAt(0) + control.slice(1).toLowerCase(), () => api("POST", `${robotPath()}/control`, { control }));
    },
    manual(primitive, otp) {
      const needsOtp = primitive === "APPROACH" || primitive === "REACH";
      const body = needsOtp ? { primitive, otp } : { primitive };
      return run(`Manual ${LABELS.primitive[primitive]}${needsOtp ? " → " + otp : ""}`, () => api("POST", `${robotPath()}/primitive`, body));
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
