// A minimal somtrack client for the browser: no library, just WebSocket and JSON.
//
//   import { connectSomtrack } from "./browser_client.js";
//   const conn = connectSomtrack("ws://127.0.0.1:8765/ws", {
//     joints: ["l_wrist", "r_wrist"], maxRateHz: 30,
//     onFrame: (frame) => console.log(frame.frame, frame.subjects),
//   });
//   // later: conn.close();
//
// Positions are DTrack room coordinates: millimetres, right-handed, Z up. For three.js (Y up)
// use roomToThree below; for Unity see the README ("Writing a client").
//
// The subscription applies from the next frame on: one or two frames sent before it may still
// carry every joint.
//
// A page served from another origin than the service needs that origin in the service's
// `allowed_origins` setting (SOMTRACK_ALLOWED_ORIGINS); pages the service serves itself need
// nothing. The connection comes back by itself (backoff 0.5 s .. 5 s) when the service restarts.

export function connectSomtrack(url, { joints = null, subjects = null, maxRateHz = null,
  unlabeled = false, onHello = () => {}, onFrame = () => {}, onStatus = () => {} } = {}) {
  let ws = null;
  let closed = false;
  let backoff = 500;

  function open() {
    onStatus("connecting");
    ws = new WebSocket(url);
    ws.onopen = () => {
      backoff = 500;
      const sub = { type: "subscribe", unlabeled };
      if (joints) sub.joints = joints;
      if (subjects) sub.subjects = subjects;
      if (maxRateHz) sub.max_rate_hz = maxRateHz;
      ws.send(JSON.stringify(sub));
      onStatus("open");
    };
    ws.onmessage = (event) => {
      const msg = JSON.parse(event.data);
      if (msg.type === "hello") onHello(msg);
      else if (msg.type === "frame") onFrame(msg);
      else if (msg.type === "error") console.warn("somtrack:", msg.message);
    };
    ws.onclose = () => {
      onStatus("closed");
      if (closed) return;
      setTimeout(open, backoff);
      backoff = Math.min(backoff * 2, 5000);
    };
  }

  open();
  return { close() { closed = true; if (ws) ws.close(); } };
}

// DTrack room (mm, Z up) -> three.js (metres, Y up); both right-handed, so no mirroring.
export function roomToThree([x, y, z]) {
  return [x / 1000, z / 1000, -y / 1000];
}
