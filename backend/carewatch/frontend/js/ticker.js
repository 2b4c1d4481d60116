// A dedicated worker that only ticks.  Browsers throttle the timers of a
// background tab (Chrome: to once a minute after five minutes hidden); a
// worker's timers are not, so alerts raised while the tab is hidden are still
// fetched and sounded within seconds.
setInterval(() => postMessage("tick"), 1000);
