// `rig-server serve` with Foxglove live, for the tests that connect Foxglove clients to it.
import { spawn } from "node:child_process";
import fs from "node:fs";
import readline from "node:readline";

/**
 * Start `rig-server serve --bind 127.0.0.1:0 --foxglove 127.0.0.1:0 --foxglove-hz HZ` on a fresh
 * data directory; its stderr goes to `log`. Resolves once it printed both `LISTENING http://…`
 * and `FOXGLOVE ws://…`: { child, http, ws, stop }.
 */
export function startRig({ bin, dataDir, hz, log }) {
  const child = spawn(
    bin,
    ["serve", "--bind", "127.0.0.1:0", "--data-dir", dataDir,
      "--foxglove", "127.0.0.1:0", "--foxglove-hz", String(hz)],
    { stdio: ["ignore", "pipe", "pipe"], env: { ...process.env, RUST_LOG: process.env.RUST_LOG || "warn" } },
  );
  child.stderr.pipe(fs.createWriteStream(log));
  const stop = async () => {
    if (child.exitCode !== null) return;
    const exited = new Promise((r) => child.once("exit", r));
    child.kill("SIGTERM");
    await Promise.race([exited, new Promise((r) => setTimeout(r, 5000))]);
    if (child.exitCode === null) child.kill("SIGKILL");
  };
  return new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error("rig-server printed no LISTENING and FOXGLOVE lines in 20 s")), 20000);
    child.on("exit", (code) => reject(new Error(`rig-server exited early with ${code}; see ${log}`)));
    let http, ws;
    readline.createInterface({ input: child.stdout }).on("line", (line) => {
      http = line.match(/^LISTENING (http:\/\/\S+)$/)?.[1] ?? http;
      ws = line.match(/^FOXGLOVE (ws:\/\/\S+)$/)?.[1] ?? ws;
      if (http && ws) {
        clearTimeout(timer);
        resolve({ child, http, ws, stop });
      }
    });
  });
}

/** POST /api/trials on the rig at `http`; the new trial's id. */
export async function startTrial(http, body) {
  const r = await fetch(`${http}/api/trials`, {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify(body),
  });
  if (r.status !== 201) throw new Error(`POST /api/trials: ${r.status} ${await r.text()}`);
  return (await r.json()).id;
}

/** Poll GET /api/trials/{id} until the trial is neither queued nor running (or `timeoutMs`). */
export async function waitTrial(http, id, timeoutMs = 60000) {
  const deadline = Date.now() + timeoutMs;
  let t;
  do {
    t = await (await fetch(`${http}/api/trials/${id}`)).json();
    if (t.status !== "queued" && t.status !== "running") break;
    await new Promise((r) => setTimeout(r, 250));
  } while (Date.now() < deadline);
  return t;
}
