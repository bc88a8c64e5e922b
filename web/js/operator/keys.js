// Keyboard shortcuts of the operator console; each is printed on its button (<kbd>).
//
//   Space / S      E-STOP (outside text fields; the button is always on screen)
//   Enter          approve the pending proposal (with the OTP chosen below)
//   1 2 3, ← ↑ →   choose LEFT / MIDDLE / RIGHT (also the manual OTP)
//   Esc            reject ("not now"); in auto mode veto the proposal
//   H R V X        hold, resume, reverse, veto the running primitive
//   A C T G        manual approach, reach, retract, storage exchange

const OTP_KEYS = {
  "1": "LEFT", "2": "MIDDLE", "3": "RIGHT",
  ArrowLeft: "LEFT", ArrowUp: "MIDDLE", ArrowDown: "MIDDLE", ArrowRight: "RIGHT",
};
const CONTROL_KEYS = { h: "HOLD", r: "RESUME", v: "REVERSE" };
const MANUAL_KEYS = { a: "APPROACH", c: "REACH", t: "RETRACT", g: "STORAGE_EXCHANGE" };

function typing(target) {
  return target instanceof HTMLElement && (target.isContentEditable || ["INPUT", "TEXTAREA", "SELECT"].includes(target.tagName));
}

export function wireKeys(handlers) {
  document.addEventListener("keydown", (event) => {
    if (event.ctrlKey || event.metaKey || event.altKey) return;
    const key = event.key.length === 1 ? event.key.toLowerCase() : event.key;
    if (typing(event.target)) {
      if (key === "Escape") event.target.blur();
      return;
    }
    let handled = true;
    if (key === " " || key === "s") handlers.estop();
    else if (event.repeat) handled = key === "Enter"; // never repeat an action by holding a key
    else if (key === "Enter") handlers.approve();
    else if (key in OTP_KEYS) handlers.chooseOtp(OTP_KEYS[key]);
    else if (key === "Escape") handlers.reject();
    else if (key in CONTROL_KEYS) handlers.control(CONTROL_KEYS[key]);
    else if (key === "x") handlers.veto();
    else if (key in MANUAL_KEYS) handlers.manual(MANUAL_KEYS[key]);
    else handled = false;
    // A focused button must not also "click" on Enter/Space: one key, one action.
    if (handled) event.preventDefault();
  });
}
