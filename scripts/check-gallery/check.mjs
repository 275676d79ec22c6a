// Loads DIR/index.html (written by `astra eval --render-failures DIR`) in headless Chromium
// and checks that the page loads, has one figure per GIF in DIR, and shows every image
// (loaded, decoded, 320 x 240, laid out at a visible size). Prints what it found; exits 1 on
// any problem.
//
//   cd scripts/check-gallery && npm install && node check.mjs DIR [--screenshot FILE]
import { chromium } from "playwright-core";
import { readdirSync } from "node:fs";
import { resolve } from "node:path";
import { pathToFileURL } from "node:url";

const args = process.argv.slice(2);
const dir = args[0];
if (!dir) {
  console.error("usage: node check.mjs DIR [--screenshot FILE]");
  process.exit(2);
}
const shot = args.includes("--screenshot") ? args[args.indexOf("--screenshot") + 1] : null;
const gifs = readdirSync(dir).filter((f) => f.endsWith(".gif")).sort();
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM ?? "/usr/bin/chromium",
  args: [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
  ],
});
let problems = [];
try {
  const page = await browser.newPage({ viewport: { width: 1400, height: 1000 } });
  const errors = [];
  page.on("pageerror", (e) => errors.push(String(e)));
  page.on("requestfailed", (r) => errors.push(`failed to load ${r.url()}`));
  const response = await page.goto(pathToFileURL(resolve(dir, "index.html")).href, { waitUntil: "load" });
  if (!response || !response.ok()) problems.push("index.html did not load");
  const images = await page.$$eval("img", (imgs) =>
    imgs.map((i) => ({
      src: i.getAttribute("src"),
      complete: i.complete,
      natural: [i.naturalWidth, i.naturalHeight],
      shown: [i.getBoundingClientRect().width, i.getBoundingClientRect().height],
    })),
  );
  const figures = await page.$$eval("figure", (f) => f.length);
  if (figures !== gifs.length) problems.push(`${figures} figures for ${gifs.length} GIFs`);
  const listed = images.map((i) => i.src).sort();
  if (JSON.stringify(listed) !== JSON.stringify(gifs)) problems.push(`images ${listed} are not the GIFs ${gifs}`);
  for (const i of images) {
    if (!i.complete || i.natural[0] !== 320 || i.natural[1] !== 240) problems.push(`${i.src}: not decoded (${i.natural})`);
    if (i.shown[0] < 320 || i.shown[1] < 240) problems.push(`${i.src}: shown at ${i.shown}`);
  }
  problems.push(...errors);
  if (shot) await page.screenshot({ path: shot, fullPage: false });
  console.log(`${dir}/index.html: ${figures} figures, ${images.filter((i) => i.complete && i.natural[0] > 0).length} of ${images.length} images shown`);
} finally {
  await browser.close();
}
if (problems.length) {
  for (const p of problems) console.error(`problem: ${p}`);
  process.exit(1);
}
