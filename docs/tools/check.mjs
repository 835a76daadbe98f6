// The docs as a reader sees them: serve the built site on 127.0.0.1, load every page in headless
// Chromium, and fail on what a broken page shows.
//
//   node docs/tools/check.mjs [SITE_DIR] [SHOTS_DIR]      (defaults: site, site-check)
//
// Failure classes, counted per page and in total:
//   backticks      a visible ``` (a code fence the Markdown did not take as one)
//   raw-maths      \[, \( or $$ left in the rendered text, outside code (maths KaTeX did not render)
//   maths-error    a KaTeX (.katex-error) or MathJax (mjx-merror) error element
//   broken-image   an <img> that did not load
//   console-error  a JavaScript console error or uncaught exception (a missing script or font too)
//   external       a request to any host but the local server (the site must work offline)
// Full-page screenshots of a few pages go to SHOTS_DIR. Chromium is /usr/bin/chromium (Debian's
// package; CHROMIUM overrides it), driven by playwright-core, which downloads no browser.
import fs from "node:fs";
import http from "node:http";
import os from "node:os";
import path from "node:path";
import { chromium } from "playwright-core";

const SITE = path.resolve(process.argv[2] ?? "site");
const SHOTS = path.resolve(process.argv[3] ?? "site-check");
const BROWSER = process.env.CHROMIUM ?? "/usr/bin/chromium";
const SCREENSHOTS = {
  "index.html": "home.png",
  "getting-started/index.html": "getting-started.png",
  "concepts/index.html": "concepts.png",
  "algorithms/adril/index.html": "adril.png",
  "results/index.html": "results.png",
};
const CLASSES = ["backticks", "raw-maths", "maths-error", "broken-image", "console-error", "external"];
const TYPES = {
  ".html": "text/html; charset=utf-8", ".js": "text/javascript", ".mjs": "text/javascript",
  ".css": "text/css", ".json": "application/json", ".svg": "image/svg+xml", ".png": "image/png",
  ".jpg": "image/jpeg", ".gif": "image/gif", ".ico": "image/x-icon", ".woff": "font/woff",
  ".woff2": "font/woff2", ".ttf": "font/ttf", ".xml": "application/xml", ".txt": "text/plain",
};

function pagesOf(dir) {
  const out = [];
  for (const entry of fs.readdirSync(dir, { withFileTypes: true, recursive: true })) {
    if (!entry.isFile() || !entry.name.endsWith(".html") || entry.name === "404.html") continue;
    const rel = path.relative(SITE, path.join(entry.parentPath ?? entry.path, entry.name));
    if (!rel.startsWith("assets" + path.sep)) out.push(rel.split(path.sep).join("/"));
  }
  return out.sort();
}

function serve() {
  const server = http.createServer((req, res) => {
    let rel = decodeURIComponent(new URL(req.url, "http://x").pathname);
    if (rel.endsWith("/")) rel += "index.html";
    const file = path.join(SITE, path.normalize(rel));
    if (!file.startsWith(SITE) || !fs.existsSync(file) || !fs.statSync(file).isFile()) {
      res.writeHead(404).end("not found");
      return;
    }
    res.writeHead(200, { "content-type": TYPES[path.extname(file)] ?? "application/octet-stream" });
    fs.createReadStream(file).pipe(res);
  });
  return new Promise((resolve) => server.listen(0, "127.0.0.1", () => resolve(server)));
}

// Runs in the page: what a reader would see wrong, by class.
async function inspect() {
  for (const img of document.images) img.loading = "eager";
  await Promise.all([...document.images].map((img) => (img.complete ? null
    : new Promise((done) => { img.addEventListener("load", done); img.addEventListener("error", done); }))));
  const found = { "backticks": [], "raw-maths": [], "maths-error": [], "broken-image": [] };
  for (const img of document.images) {
    if (img.naturalWidth === 0) found["broken-image"].push(img.getAttribute("src"));
  }
  // an arithmatex element KaTeX did not turn into maths (whatever its text shows)
  for (const el of document.querySelectorAll(".arithmatex")) {
    if (!el.querySelector(".katex, mjx-container")) found["raw-maths"].push(el.textContent.slice(0, 60));
  }
  found.equations = document.querySelectorAll(".arithmatex .katex, .arithmatex mjx-container").length;
  for (const el of document.querySelectorAll(".katex-error, mjx-merror")) {
    found["maths-error"].push((el.getAttribute("title") || el.textContent).slice(0, 80));
  }
  const root = document.querySelector("article") ?? document.body;
  const visible = root.cloneNode(true);
  // KaTeX keeps the source in hidden MathML; the copy buttons and header links are no content
  for (const el of visible.querySelectorAll(".katex-mathml, script, style, noscript")) el.remove();
  const holder = document.createElement("div");
  holder.style.cssText = "position:absolute;left:-99999px;top:0;width:1200px";
  holder.append(visible);
  document.body.append(holder);
  const text = visible.innerText;
  for (const el of visible.querySelectorAll("pre, code")) el.remove();
  const prose = visible.innerText;
  holder.remove();
  const around = (t, i) => t.slice(Math.max(0, i - 30), i + 40).replace(/\s+/g, " ");
  for (let i = text.indexOf("```"); i >= 0; i = text.indexOf("```", i + 3)) found["backticks"].push(around(text, i));
  for (const m of prose.matchAll(/\\\[|\\\(|\$\$/g)) found["raw-maths"].push(around(prose, m.index));
  return found;
}

async function main() {
  if (!fs.existsSync(path.join(SITE, "index.html"))) throw new Error(`${SITE}/index.html: build the site first (make docs)`);
  const pages = pagesOf(SITE);
  fs.mkdirSync(SHOTS, { recursive: true });
  const server = await serve();
  const base = `http://127.0.0.1:${server.address().port}/`;
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), "moma-docs-check-"));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: BROWSER,
    headless: true,
    viewport: { width: 1280, height: 900 },
    args: ["--no-sandbox", "--headless", "--disable-gpu", "--disable-quic", "--no-first-run",
      "--disable-background-networking", "--disable-component-update", "--disable-sync"],
  });
  const totals = Object.fromEntries(CLASSES.map((c) => [c, 0]));
  const pagesWith = Object.fromEntries(CLASSES.map((c) => [c, 0]));
  let equations = 0;
  try {
    for (const rel of pages) {
      const page = await context.newPage();
      const found = Object.fromEntries(CLASSES.map((c) => [c, []]));
      page.on("console", (msg) => { if (msg.type() === "error") found["console-error"].push(msg.text().slice(0, 120)); });
      page.on("pageerror", (err) => found["console-error"].push(String(err).slice(0, 120)));
      await page.route("**/*", (route) => {
        const url = route.request().url();
        if (url.startsWith(base) || url.startsWith("data:")) return route.continue();
        if (!found["external"].includes(url.slice(0, 120))) found["external"].push(url.slice(0, 120));
        return route.abort();
      });
      await page.goto(base + rel, { waitUntil: "networkidle" });
      await page.evaluate(() => document.fonts.ready);
      const seen = await page.evaluate(inspect);
      equations += seen.equations;
      delete seen.equations;
      for (const [c, items] of Object.entries(seen)) found[c].push(...items);
      if (SCREENSHOTS[rel]) await page.screenshot({ path: path.join(SHOTS, SCREENSHOTS[rel]), fullPage: true });
      await page.close();
      for (const c of CLASSES) {
        if (!found[c].length) continue;
        totals[c] += found[c].length;
        pagesWith[c] += 1;
        console.log(`${rel}: ${c} x${found[c].length}: ${found[c].slice(0, 3).join(" | ")}`);
      }
    }
  } finally {
    await context.close();
    server.close();
    fs.rmSync(profile, { recursive: true, force: true });
  }
  const failed = CLASSES.filter((c) => totals[c] > 0);
  console.log(`docs-check: ${pages.length} pages, ${equations} equations rendered; ` + CLASSES.map((c) => `${c} ${totals[c]} on ${pagesWith[c]} pages`).join(", "));
  console.log(`docs-check: screenshots in ${path.relative(process.cwd(), SHOTS) || "."}/: ${Object.values(SCREENSHOTS).join(", ")}`);
  if (failed.length) {
    console.log(`docs-check: FAILED (${failed.join(", ")})`);
    process.exitCode = 1;
  } else {
    console.log("docs-check: passed");
  }
}

main().catch((err) => { console.error(err); process.exitCode = 2; });
