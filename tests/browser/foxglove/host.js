// The web host for Foxglove Studio 1.48.0, the prebuilt UMD bundle in the npm package
// @foxglove/studio-base (the package ships the app but no page to run it in):
// supplies an app-configuration store and a layout store (in-memory, seeded
// with the layout fetched from /layout.json under id "hilrig"), and the data sources:
// an MCAP file, a file by URL, and a live Foxglove WebSocket connection.
(async function main() {
  const S = self; // UMD bundle put its exports on self
  const h = React.createElement;

  class MemAppConfiguration {
    constructor(defaults) { this.values = new Map(Object.entries(defaults)); this.listeners = new Map(); }
    get(key) { return this.values.get(key); }
    async set(key, value) {
      this.values.set(key, value);
      for (const cb of this.listeners.get(key) ?? []) cb(value);
    }
    addChangeListener(key, cb) { if (!this.listeners.has(key)) this.listeners.set(key, new Set()); this.listeners.get(key).add(cb); }
    removeChangeListener(key, cb) { this.listeners.get(key)?.delete(cb); }
  }

  class MemLayoutStorage {
    constructor() { this.ns = new Map(); }
    _m(ns) { if (!this.ns.has(ns)) this.ns.set(ns, new Map()); return this.ns.get(ns); }
    async list(ns) { return [...this._m(ns).values()]; }
    async get(ns, id) { return this._m(ns).get(id); }
    async put(ns, layout) { this._m(ns).set(layout.id, layout); return layout; }
    async delete(ns, id) { this._m(ns).delete(id); }
    async importLayouts({ fromNamespace, toNamespace }) {
      for (const l of await this.list(fromNamespace)) { await this.put(toNamespace, l); await this.delete(fromNamespace, l.id); }
    }
  }

  const layoutData = await (await fetch("/layout.json")).json();
  const layoutStorage = new MemLayoutStorage();
  const now = new Date().toISOString();
  await layoutStorage.put("local", {
    id: "hilrig", name: "hilrig", permission: "CREATOR_WRITE",
    baseline: { data: layoutData, savedAt: now }, working: undefined, syncInfo: undefined,
  });
  // Select it as the current layout too (in addition to ?layoutId=hilrig).
  // ...and mark the 3D panel's settings hint as already dismissed (as after a person's first visit).
  localStorage.setItem("studio.profile-data", JSON.stringify({ currentLayoutId: "hilrig", onboarding: { settingsTooltipShownForPanelTypes: ["3D"] } }));

  S.installDevtoolsFormatters();
  S.overwriteFetch();
  await S.waitForFonts();
  await S.initI18n();

  const appConfiguration = new MemAppConfiguration({
    [S.AppSetting.COLOR_SCHEME ?? "colorScheme"]: "dark",
    [S.AppSetting.TIMEZONE ?? "timezone"]: "UTC",
    [S.AppSetting.TIME_FORMAT ?? "time.format"]: "SEC", // seconds since epoch = seconds into the trial
    [S.AppSetting.SHOW_OPEN_DIALOG_ON_STARTUP ?? "ui.open-dialog-startup"]: false,
  });
  // Hold the player's start until the layout's panels are mounted and subscribed,
  // as happens when a person opens a file into an already-loaded layout.
  // Otherwise the first 99 ms of messages (all but one /foxglove/log line sit at t=0)
  // are read before the Log panel subscribes, and it only gets the backfilled last one.
  // (The workspace remounts its panels when a new player is selected, so wait from that moment.)
  const wantPanels = layoutData && layoutData.configById ? Object.keys(layoutData.configById).length : 1;
  const layoutReady = () => new Promise((resolve) => {
    const t0 = Date.now();
    const poll = () => {
      const n = document.querySelectorAll('[data-testid="panel-menu"]').length;
      if ((n >= wantPanels && Date.now() - t0 > 2000) || Date.now() - t0 > 30000) setTimeout(resolve, 1000);
      else setTimeout(poll, 200);
    };
    poll();
  });
  function gated(factory) {
    const init = factory.initialize.bind(factory);
    factory.initialize = (args) => {
      const player = init(args);
      if (player && typeof player.setListener === "function") {
        const setListener = player.setListener.bind(player);
        const ready = layoutReady();
        player.setListener = (listener) => { void ready.then(() => setListener(listener)); };
      }
      return player;
    };
    return factory;
  }
  const dataSources = [
    gated(new S.McapLocalDataSourceFactory()), // first: a dropped/opened .mcap file picks the first match
    gated(new S.RemoteDataSourceFactory()),
    gated(new S.FoxgloveWebSocketDataSourceFactory()), // live: ?ds=foxglove-websocket&ds.url=ws://…
  ];
  const extensionLoaders = [];
  ReactDOM.render(
    h(S.App, {
      deepLinks: [window.location.href],
      dataSources, appConfiguration, layoutStorage, extensionLoaders,
      enableGlobalCss: true,
    }),
    document.getElementById("root"),
  );
})().catch((err) => { console.error("host failed", err); document.body.innerText = "host failed: " + err; });
