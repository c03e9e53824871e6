// Drive the `rigpapr view` page in headless Chromium (playwright-core, the system's Chromium) and
// screenshot its canvas at given frames; also exercise the page's controls.
// Usage: node view_shot.mjs JOB.json
//   JOB = {"chromium": "/usr/bin/chromium", "pages": [{"url", "frames": [n...], "out": "prefix",
//          "clip": i (optional), "ui": true|false (exercise play/pause, slider, clip selector)}]}
// Output (stdout, JSON): {"chromium": version, "pages": [{"info", "error", "shots": [png paths],
//                          "ui": {...}}]}
import fs from "node:fs";
import { chromium } from "playwright-core";

const job = JSON.parse(fs.readFileSync(process.argv[2], "utf8"));
const browser = await chromium.launch({
  executablePath: job.chromium,
  headless: true,
  args: ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-quic",
         "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
const out = { chromium: browser.version(), pages: [] };
try {
  for (const p of job.pages) {
    const page = await browser.newPage({ viewport: { width: p.width ?? 800, height: p.height ?? 600 }, deviceScaleFactor: 1 });
    const logs = [];
    page.on("console", (m) => logs.push(`${m.type()}: ${m.text()}`));
    page.on("pageerror", (e) => logs.push(`pageerror: ${e.message}`));
    const res = { info: null, error: null, shots: [], ui: null, logs };
    try {
      await page.goto(p.url);
      res.info = await page.evaluate(() => window.rigpapr.ready);
      if (p.clip !== undefined) await page.evaluate((c) => window.rigpapr.setClip(c), p.clip);
      if (p.ui) {
        const ui = {};
        ui.before = await page.evaluate(() => window.rigpapr.info());
        await page.click("#play");
        ui.afterPlayClick = await page.evaluate(() => window.rigpapr.info());
        await page.waitForTimeout(400);
        await page.click("#play");
        ui.afterPauseClick = await page.evaluate(() => window.rigpapr.info());
        await page.locator("#frame").fill(String(ui.before.slider.max));
        ui.afterSlider = await page.evaluate(() => window.rigpapr.info());
        const opts = await page.locator("#clip option").count();
        if (opts > 1) {
          await page.selectOption("#clip", "1");
          ui.afterClipSelect = await page.evaluate(() => window.rigpapr.info());
        }
        ui.clipSelectorVisible = await page.locator("#clip").isVisible();
        ui.playButtonText = await page.locator("#play").textContent();
        res.ui = ui;
        await page.screenshot({ path: `${p.out}_page.png` });
      }
      for (const f of p.frames) {
        await page.evaluate((n) => window.rigpapr.setFrame(n), f);
        const path = `${p.out}_f${f}.png`;
        await page.locator("canvas").screenshot({ path });
        res.shots.push(path);
      }
    } catch (e) {
      res.error = String(e && e.message ? e.message : e);
    }
    out.pages.push(res);
    await page.close();
  }
} finally {
  await browser.close();
}
process.stdout.write(JSON.stringify(out));
