// Foxglove live with the protocol's own client library: `rig-server serve --foxglove 127.0.0.1:0`
// is joined by two FoxgloveClients from the npm package @foxglove/ws-protocol (over the npm `ws`
// WebSocket), one asking for the subprotocol `foxglove.websocket.v1` (as that library, Lichtblick
// and Foxglove Studio 1.x do), one for `foxglove.sdk.v1` (as current Foxglove releases do). Both
// must see the four channels, subscribe to them, and receive a 5 s real-time trial flown through
// the dashboard's API: every channel in order, and at least 95 % of the messages `--foxglove-hz`
// gives for 5 s. A client offering neither name is refused with a 400 that says which it speaks.
//
// HILRIG_BIN  the rig-server binary (required)
import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import fs from "node:fs";
import os from "node:os";
import path from "node:path";
import { fileURLToPath } from "node:url";
import WebSocket from "ws";
import wsProtocol from "@foxglove/ws-protocol";

import { startRig, startTrial, waitTrial } from "./foxglove/rig.mjs";

const { FoxgloveClient } = wsProtocol;
const here = path.dirname(fileURLToPath(import.meta.url));
const artifacts = process.env.HILRIG_ARTIFACTS || path.resolve(here, "../../target/browser-artifacts");
const TOPICS = ["/foxglove/log", "/foxglove/scene", "/foxglove/tf", "/hilrig/live"];
const HZ = 25;
const DURATION_S = 5;

let rig, base, foxgloveUrl, tmp;

/** A FoxgloveClient over `ws` offering `subprotocol`; resolves once it has all four channels. */
function connect(subprotocol) {
  const socket = new WebSocket(foxgloveUrl, [subprotocol]);
  const client = new FoxgloveClient({ ws: socket });
  const seen = { socket, client, serverInfo: null, channels: new Map(), messages: [] };
  client.on("serverInfo", (info) => { seen.serverInfo = info; });
  client.on("message", (m) => seen.messages.push({ sub: m.subscriptionId, logTime: m.timestamp, data: Buffer.from(m.data.buffer, m.data.byteOffset, m.data.byteLength) }));
  return new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`${subprotocol}: not all channels advertised in 10 s (${[...seen.channels.values()].map((c) => c.topic)})`)), 10000);
    client.on("error", (e) => { clearTimeout(timer); reject(e); });
    client.on("advertise", (channels) => {
      for (const c of channels) seen.channels.set(c.id, c);
      if (TOPICS.every((t) => [...seen.channels.values()].some((c) => c.topic === t))) {
        clearTimeout(timer);
        resolve(seen);
      }
    });
  });
}

/** Subscribe to every channel: subscription id → topic. */
function subscribeAll(seen) {
  seen.topicOf = new Map();
  for (const c of seen.channels.values()) seen.topicOf.set(seen.client.subscribe(c.id), c.topic);
}

before(async () => {
  const bin = process.env.HILRIG_BIN;
  assert.ok(bin, "set HILRIG_BIN to the rig-server binary");
  assert.ok(fs.existsSync(bin), `HILRIG_BIN ${bin} does not exist`);
  fs.mkdirSync(artifacts, { recursive: true });
  tmp = fs.mkdtempSync(path.join(os.tmpdir(), "hilrig-foxglove-live-"));
  rig = await startRig({
    bin,
    dataDir: path.join(tmp, "data"),
    hz: HZ,
    log: path.join(artifacts, "rig-server-foxglove-live.log"),
  });
  ({ http: base, ws: foxgloveUrl } = rig);
});

after(async () => {
  if (rig) await rig.stop();
  if (tmp) fs.rmSync(tmp, { recursive: true, force: true });
});

/** What one client got of trial `id`, checked: per channel in order, and how many. */
function check(name, seen, id) {
  const by = new Map(TOPICS.map((t) => [t, []]));
  for (const m of seen.messages) by.get(seen.topicOf.get(m.sub))?.push(m);
  // The live samples: all of this trial, in simulated time.
  const live = by.get("/hilrig/live").map((m) => JSON.parse(m.data.toString("utf8")));
  assert.ok(live.every((s) => s.type === "sample" && s.trial_id === id), `${name}: a sample of another trial`);
  for (let i = 1; i < live.length; i++) {
    assert.ok(live[i].t_s > live[i - 1].t_s, `${name}: /hilrig/live out of order at ${i}: ${live[i - 1].t_s} then ${live[i].t_s}`);
  }
  // The 3D channels: in the order they were logged.
  for (const t of ["/foxglove/tf", "/foxglove/scene"]) {
    const ms = by.get(t);
    for (let i = 1; i < ms.length; i++) {
      assert.ok(ms[i].logTime >= ms[i - 1].logTime, `${name}: ${t} out of order at ${i}`);
    }
  }
  // The log: started, then finished, of this trial (foxglove.Log; its strings are plain UTF-8).
  const logs = by.get("/foxglove/log").map((m) => m.data.toString("latin1"));
  const started = logs.findIndex((l) => l.includes("started") && l.includes(`trial ${id}:`));
  const finished = logs.findIndex((l) => l.includes("finished") && l.includes(`trial ${id}: completed`));
  assert.ok(started >= 0 && finished > started, `${name}: log lines ${JSON.stringify(logs)}`);
  const expected = DURATION_S * HZ;
  const counts = Object.fromEntries(TOPICS.map((t) => [t, by.get(t).length]));
  console.log(`${name}: received/expected ${JSON.stringify(counts)} / ${expected} per 3D and live channel`);
  for (const t of ["/foxglove/tf", "/foxglove/scene", "/hilrig/live"]) {
    assert.ok(counts[t] >= Math.ceil(0.95 * expected), `${name}: ${t}: ${counts[t]} of ${expected}`);
    assert.ok(counts[t] <= expected + 1, `${name}: ${t}: ${counts[t]}, more than ${HZ} Hz gives (${expected})`);
  }
  return counts;
}

test("FoxgloveClients asking for foxglove.websocket.v1 and for foxglove.sdk.v1 both get the trial", async () => {
  const legacy = await connect(FoxgloveClient.SUPPORTED_SUBPROTOCOL);
  const sdk = await connect("foxglove.sdk.v1");
  for (const [name, seen, want] of [["legacy", legacy, "foxglove.websocket.v1"], ["sdk", sdk, "foxglove.sdk.v1"]]) {
    assert.equal(seen.socket.protocol, want, `${name}: negotiated subprotocol`);
    assert.equal(seen.serverInfo?.name, "hilrig", `${name}: serverInfo`);
    assert.deepEqual(seen.serverInfo.capabilities, [], `${name}: a publish-only server offers nothing`);
    const topics = [...seen.channels.values()].map((c) => c.topic).sort();
    assert.deepEqual(topics, TOPICS, `${name}: channels`);
    console.log(`${name}: connected with ${seen.socket.protocol}; channels ${topics.join(" ")}`);
    subscribeAll(seen);
  }
  await new Promise((r) => setTimeout(r, 300)); // the subscriptions land before the trial starts
  const id = await startTrial(base, { board: "in-process", timing: "realtime", duration_s: DURATION_S });
  const trial = await waitTrial(base, id);
  assert.equal(trial.status, "completed", `the trial: ${JSON.stringify(trial).slice(0, 300)}`);
  await new Promise((res) => setTimeout(res, 1000)); // the last messages on their way
  check("legacy", legacy, id);
  check("sdk", sdk, id);
  legacy.client.close();
  sdk.client.close();
});

test("a client offering neither name is refused, told which subprotocols are spoken", async () => {
  const socket = new WebSocket(foxgloveUrl, ["foxglove.websocket.v2"]);
  const { status, body } = await new Promise((resolve, reject) => {
    socket.on("open", () => reject(new Error("the upgrade was accepted")));
    socket.on("error", reject);
    socket.on("unexpected-response", (_req, res) => {
      let body = "";
      res.on("data", (d) => { body += d; });
      res.on("end", () => resolve({ status: res.statusCode, body }));
    });
  });
  console.log(`bogus subprotocol: ${status} ${body.trim()}`);
  assert.equal(status, 400);
  assert.match(body, /foxglove\.websocket\.v1, foxglove\.sdk\.v1/);
});
