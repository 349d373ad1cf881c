// The page's shared mutable values, one object every module reads and writes.
export const state = {
  /// `GET /api/presets`: controllers with their gains, scenarios, options and defaults.
  presets: null,
  /// The trials the list last showed (the trial page's overlay choices).
  trialsCache: [],
  /// The live strip charts, by panel: euler, omega, torque, pwm.
  charts: null,
  /// The trial the live panel follows.
  currentLive: null,
  /// When (`performance.now()`) the live stream last said whether the board is armed: a board
  /// poll sent before then is older news and leaves the armed lamp alone.
  armedSeenAt: 0,
};
