// What the end-to-end files share (not a test file: e2e/all.mjs runs run.mjs and
// `*.e2e.mjs`): the headless Debian Chromium they launch and the frame pacing of their
// pages.
//
// Pages render the 3D view in software (SwiftShader) on the tests' two cores, where each
// frame's draw calls cost more than its pixels (a page that only clears a 480x270 WebGL
// canvas at 60 fps keeps the GPU process at half a core): pages draw at 20 fps (the slow
// laptop's rate) in 480x270 unless a check needs the full window or the browser's own
// rate, and every page draws at the browser's own rate in 1280x720 when the docs'
// screenshots are taken (`E2E_DOCS_SCREENSHOTS`).

import { chromium } from "playwright-core";

/** `E2E_DOCS_SCREENSHOTS`: full-size pages at the browser's own rate, for docs/screenshots. */
export const DOCS = !!process.env.E2E_DOCS_SCREENSHOTS;
/** The full window. */
export const FULL_VIEWPORT = { width: 1280, height: 720 };
/** The pages of checks that need neither the full window nor the browser's own rate. */
export const SMALL_VIEWPORT = { width: 480, height: 270 };

/** Debian's Chromium, headless, software WebGL; `extraArgs` appended.
 *
 * The pages' WebGL runs in SwiftShader; the compositor does not (`--disable-gpu-compositing`):
 * composited in SwiftShader too, each frame was drawn twice in software. Measured on two
 * cores, each file alone: run.mjs 97.7 -> 91.3 s (148 -> 117 s of CPU), flow.e2e.mjs
 * 67.8 -> 63.0 s (99 -> 81 s), netcode.e2e.mjs 98 -> 79-85 s of CPU in the same 54-56 s. */
export function launchChromium(extraArgs = []) {
  return chromium.launch({
    executablePath: "/usr/bin/chromium",
    args: ["--no-sandbox", "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync",
      "--disable-quic", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
      "--disable-gpu-compositing", ...extraArgs],
  });
}

/** Paces the frame loop of every page of `ctx` at `fps` (a `requestAnimationFrame` shim);
 * 0 (or 60 and more) leaves the browser's own rate. */
export async function paceFrames(ctx, fps) {
  if (fps > 0 && fps < 60) {
    await ctx.addInitScript((ms) => {
      window.requestAnimationFrame = (cb) => setTimeout(() => cb(performance.now()), ms);
    }, 1000 / fps);
  }
}
