// Off the main thread: the pixel decimation of the plots that draw large runs. A Decimator
// (decimation.js, where the protocol is described) keeps every run's samples as the page
// forwards them and answers each plot's request with the buckets to draw, so the page's
// main thread only draws 2 × width points per line and never reads the samples for it.

import { Decimator, transferables } from "./decimation.js";

const decimator = new Decimator();

self.onmessage = (e) => {
  const answer = decimator.handle(e.data);
  if (answer) self.postMessage(answer, transferables(answer));
};
