// Runs every end-to-end file in this folder: run.mjs (the main walk-through) and every
// `*.e2e.mjs`, one after another (each starts its own server and browser); fails if any fails.
import { readdirSync } from "node:fs";
import { spawnSync } from "node:child_process";
import path from "node:path";

const here = path.dirname(new URL(import.meta.url).pathname);
const files = ["run.mjs", ...readdirSync(here).filter((f) => f.endsWith(".e2e.mjs")).sort()];
let failed = [];
for (const f of files) {
  console.log(`== e2e ${f}`);
  const r = spawnSync(process.execPath, [path.join(here, f)], { stdio: "inherit" });
  if (r.status !== 0) failed.push(`${f} (exit ${r.status ?? r.signal})`);
}
if (failed.length) {
  console.error(`e2e failed: ${failed.join(", ")}`);
  process.exit(1);
}
