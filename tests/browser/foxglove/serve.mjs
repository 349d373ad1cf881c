// A static server for the Foxglove Studio web host (index.html, host.js), the app's prebuilt
// bundle from node_modules, one trial's MCAP file and a layout — with CORS and byte ranges, as
// Foxglove's remote-file source reads a file opened by URL.
import http from "node:http";
import fs from "node:fs";
import path from "node:path";

const TYPES = {
  ".html": "text/html",
  ".js": "text/javascript",
  ".json": "application/json",
  ".wasm": "application/wasm",
  ".png": "image/png",
  ".ttf": "font/ttf",
  ".woff2": "font/woff2",
  ".svg": "image/svg+xml",
};

/** Serve on 127.0.0.1 at a free port; resolves to { url, close }. */
export function serve({ modules, host, mcap, layout }) {
  const routes = new Map([
    ["/", path.join(host, "index.html")],
    ["/host.js", path.join(host, "host.js")],
    ["/layout.json", layout],
    ["/trial.mcap", mcap],
    ["/vendor/react.production.min.js", path.join(modules, "react/umd/react.production.min.js")],
    [
      "/vendor/react-dom.production.min.js",
      path.join(modules, "react-dom/umd/react-dom.production.min.js"),
    ],
  ]);
  const studio = path.join(modules, "@foxglove/studio-base");
  const resolve = (u) => {
    if (routes.has(u)) return routes.get(u);
    if (u.startsWith("/studio-base/")) {
      const f = path.join(studio, path.normalize(u.slice("/studio-base/".length)));
      return f.startsWith(studio + path.sep) ? f : null;
    }
    return null;
  };
  const server = http.createServer((req, res) => {
    const u = decodeURIComponent(new URL(req.url, "http://x").pathname);
    res.setHeader("Access-Control-Allow-Origin", "*");
    res.setHeader("Access-Control-Allow-Headers", "Range");
    res.setHeader("Access-Control-Expose-Headers", "Content-Length, Content-Range, Accept-Ranges");
    if (req.method === "OPTIONS") {
      res.writeHead(204);
      return res.end();
    }
    const f = resolve(u);
    let st;
    try {
      st = f && fs.statSync(f);
    } catch {
      st = null;
    }
    if (!st || !st.isFile()) {
      res.writeHead(404);
      return res.end("not found");
    }
    const type = TYPES[path.extname(f)] || "application/octet-stream";
    res.setHeader("Accept-Ranges", "bytes");
    res.setHeader("Cache-Control", "no-store");
    const m = /^bytes=(\d*)-(\d*)$/.exec(req.headers.range || "");
    if (m) {
      const start = m[1] === "" ? st.size - Number(m[2]) : Number(m[1]);
      const end = m[1] !== "" && m[2] !== "" ? Math.min(Number(m[2]), st.size - 1) : st.size - 1;
      if (start > end || start >= st.size) {
        res.writeHead(416, { "Content-Range": `bytes */${st.size}` });
        return res.end();
      }
      res.writeHead(206, {
        "Content-Type": type,
        "Content-Length": end - start + 1,
        "Content-Range": `bytes ${start}-${end}/${st.size}`,
      });
      return req.method === "HEAD" ? res.end() : fs.createReadStream(f, { start, end }).pipe(res);
    }
    res.writeHead(200, { "Content-Type": type, "Content-Length": st.size });
    return req.method === "HEAD" ? res.end() : fs.createReadStream(f).pipe(res);
  });
  return new Promise((ok) => {
    server.listen(0, "127.0.0.1", () => {
      const { port } = server.address();
      ok({ url: `http://127.0.0.1:${port}`, close: () => server.close() });
    });
  });
}
