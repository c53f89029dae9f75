// Runs every end-to-end file in this folder: run.mjs (the main walk-through) and every
// `*.e2e.mjs`, one after another (each starts its own server on its own port, its own
// database and its own browser); fails if any fails. Each file's output is printed whole
// when it ends, with its seconds (scripts/test lists them at the end).
// `node e2e/all.mjs --parallel` runs them side by side: on two cores three software-rendered
// browsers at once starve each other (run.mjs 78 s alone, 131 s beside the others) and the
// netcode and flow files' waits time out, so it is for machines with cores to spare.
import { readdirSync } from "node:fs";
import { spawn } from "node:child_process";
import path from "node:path";

const here = path.dirname(new URL(import.meta.url).pathname);
const files = ["run.mjs", ...readdirSync(here).filter((f) => f.endsWith(".e2e.mjs")).sort()];
const serial = !process.argv.includes("--parallel");

function run(f) {
  return new Promise((resolve) => {
    const t = performance.now();
    const child = spawn(process.execPath, [path.join(here, f)], { stdio: ["ignore", "pipe", "pipe"] });
    const out = [];
    child.stdout.on("data", (d) => out.push(d));
    child.stderr.on("data", (d) => out.push(d));
    child.on("close", (code, signal) => {
      const s = ((performance.now() - t) / 1000).toFixed(1);
      process.stdout.write(`== e2e ${f}\n${Buffer.concat(out).toString()}`);
      console.log(`== e2e ${f} ${code === 0 ? "passed" : "FAILED"} in ${s} s`);
      resolve(code === 0 ? null : `${f} (exit ${code ?? signal})`);
    });
  });
}

let results = [];
if (serial) {
  for (const f of files) results.push(await run(f));
} else {
  results = await Promise.all(files.map(run));
}
const failed = results.filter(Boolean);
if (failed.length) {
  console.error(`e2e failed: ${failed.join(", ")}`);
  process.exit(1);
}
