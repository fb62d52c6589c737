// The demo page: the form, the request and its progress, the player and the downloads.
// document.body.dataset.state is loading | ready | generating | done | error (tests wait on it).
import { Camera, SkeletonView } from "./viewer.js";

const $ = (id) => document.getElementById(id);
let info = null;
let upload = null;
let player = null;
// Generate is enabled only while no generation runs and no upload is being read.
const busy = { generating: false, uploading: false };

function setBusy(key, value) {
  busy[key] = value;
  $("generate").disabled = busy.generating || busy.uploading;
}

function setState(state) {
  document.body.dataset.state = state;
}

function showError(message) {
  const box = $("error");
  box.textContent = message;
  box.hidden = !message;
}

async function api(path, options = {}) {
  const response = await fetch(path, options);
  let body = null;
  try {
    body = await response.json();
  } catch {
    body = { error: `${response.status} ${response.statusText}` };
  }
  if (!response.ok) throw new Error(body.error || `${response.status} ${response.statusText}`);
  return body;
}

function actionRow(action, seconds) {
  const row = document.createElement("div");
  row.className = "action-row";
  const select = document.createElement("select");
  select.className = "action";
  for (const name of info.actions) select.add(new Option(name, name, false, name === action));
  const style = document.createElement("select");
  style.className = "style";
  style.title = "style";
  style.add(new Option("any style", ""));
  for (const name of info.styles) style.add(new Option(name, name));
  style.hidden = info.styles.length === 0;
  const duration = document.createElement("input");
  duration.className = "seconds";
  duration.type = "number";
  duration.step = "0.1";
  duration.min = "0.05";
  duration.value = seconds;
  duration.title = "seconds";
  const unit = document.createElement("span");
  unit.textContent = "s";
  const remove = document.createElement("button");
  remove.type = "button";
  remove.textContent = "×";
  remove.title = "remove";
  remove.addEventListener("click", () => {
    if ($("actions").children.length > 1) row.remove();
  });
  row.append(select, style, duration, unit, remove);
  $("actions").append(row);
}

function optionalNumber(id) {
  const value = $(id).value.trim();
  return value === "" ? null : Number(value);
}

function requestBody() {
  const actions = [...document.querySelectorAll(".action-row")].map((row) => ({
    action: row.querySelector(".action").value,
    style: row.querySelector(".style").value || null,
    seconds: Number(row.querySelector(".seconds").value),
  }));
  return {
    actions,
    num_samples: Number($("num-samples").value),
    seed: Number($("seed").value),
    temperature: Number($("temperature").value),
    top_k: optionalNumber("top-k"),
    top_p: optionalNumber("top-p"),
    guidance: Number($("guidance").value),
    guidance_style: Number($("guidance-style").value),
    foot_lock: $("foot-lock").checked,
    observed: upload ? upload.id : null,
    observed_frames: upload ? optionalNumber("observed-frames") : null,
  };
}

const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

async function generate(event) {
  event.preventDefault();
  if (busy.generating || busy.uploading) return;
  showError("");
  setState("generating");
  setBusy("generating", true);
  const progress = $("progress");
  progress.hidden = false;
  progress.value = 0;
  try {
    let job = await api("/api/generate", {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify(requestBody()),
    });
    while (job.state === "queued" || job.state === "running") {
      $("status").textContent = job.state === "queued"
        ? `queued${job.position ? ` (${job.position} ahead)` : ""}…`
        : `generating… ${Math.round(100 * job.progress)}%`;
      if (job.state === "running" && job.progress === 0) progress.removeAttribute("value");
      else progress.value = job.progress;
      await sleep(250);
      job = await api(`/api/jobs/${job.id}`);
    }
    if (job.state === "failed") throw new Error(job.error);
    const motion = await api(`/api/jobs/${job.id}/motion`);
    show(job, motion);
    $("status").textContent = `done in ${job.seconds} s`;
    setState("done");
  } catch (err) {
    $("status").textContent = "";
    showError(err.message);
    setState("error");
  } finally {
    progress.hidden = true;
    setBusy("generating", false);
  }
}

function show(job, motion) {
  if (player) player.stop();
  const views = $("views");
  views.replaceChildren();
  const camera = new Camera();
  const all = motion.samples.map((sample, i) => {
    const box = document.createElement("div");
    box.className = "view";
    box.dataset.sample = i;
    const canvas = document.createElement("canvas");
    const caption = document.createElement("div");
    caption.className = "caption";
    const name = document.createElement("span");
    name.textContent = `sample ${i + 1}`;
    const current = document.createElement("span");
    current.className = "current-action";
    caption.append(name, current);
    box.append(canvas, caption);
    views.append(box);
    const view = new SkeletonView(canvas, sample, motion.parents, camera);
    return { view, sample, current };
  });
  $("result").hidden = false;
  player = new Player(all, motion.fps, motion.observed);
  const base = `/api/jobs/${encodeURIComponent(job.id)}`;
  const link = (href, text, className) => {
    const a = document.createElement("a");
    a.href = href;
    a.download = "";
    a.textContent = text;
    if (className) a.className = className;
    return a;
  };
  const downloads = [link(`${base}/samples.npz`, "samples.npz")];
  motion.samples.forEach((sample, i) => {
    const span = document.createElement("span");
    span.append(`sample ${i + 1}: `, link(`${base}/${i}.bvh`, "BVH", "bvh"), " ");
    if (info.rig_download) {
      const rig = info.rig_download;
      span.append(link(`${base}/${i}.${encodeURIComponent(rig)}.bvh`, `BVH (${rig} rig)`, "bvh-rig"), " ");
    }
    span.append(link(`${base}/${i}.glb`, "glTF", "glb"), " ", link(`${base}/${i}.gif`, "GIF", "gif"));
    downloads.push(span);
  });
  $("downloads").replaceChildren(...downloads);
}

// Plays every view at the motion's frame rate; the scrubber and play/pause drive it.
class Player {
  constructor(views, fps, observed) {
    this.views = views;
    this.fps = fps;
    this.observed = observed;
    this.frames = Math.max(...views.map((v) => v.sample.frames));
    this.frame = 0;
    this.playing = true;
    this.last = null;
    this.scrubber = $("scrubber");
    this.scrubber.max = this.frames - 1;
    this.onInput = () => this.seek(Number(this.scrubber.value));
    this.scrubber.addEventListener("input", this.onInput);
    this.onPlay = () => this.toggle();
    $("play").addEventListener("click", this.onPlay);
    $("play").textContent = "Pause";
    this.running = true;
    this.resize = new ResizeObserver(() => this.seek(this.frame, false));
    this.resize.observe($("views"));
    this.seek(0);
    requestAnimationFrame((t) => this.tick(t));
  }

  tick(time) {
    if (!this.running) return;
    if (this.playing && this.last !== null) {
      const advance = ((time - this.last) / 1000) * this.fps;
      this.seek((this.frame + advance) % this.frames, false);
    }
    this.last = time;
    requestAnimationFrame((t) => this.tick(t));
  }

  seek(frame, fromUser = true) {
    if (fromUser) this.last = null;
    this.frame = frame;
    const whole = Math.floor(frame);
    this.scrubber.value = whole;
    $("time").textContent = `${(whole / this.fps).toFixed(2)} s / ${(this.frames / this.fps).toFixed(2)} s`;
    for (const { view, sample, current } of this.views) {
      view.draw(whole);
      const at = Math.min(whole, sample.frames - 1);
      current.textContent = at < this.observed ? "observed" : sample.labels[sample.frame_label[at]];
    }
    document.body.dataset.frame = whole;
  }

  toggle() {
    this.playing = !this.playing;
    $("play").textContent = this.playing ? "Pause" : "Play";
  }

  stop() {
    this.running = false;
    this.resize.disconnect();
    this.scrubber.removeEventListener("input", this.onInput);
    $("play").removeEventListener("click", this.onPlay);
  }
}

let uploading = 0;  // the newest upload's number: an older one's answer is ignored

async function sendUpload() {
  const file = $("observed-file").files[0];
  if (!file) return;
  const mine = ++uploading;
  showError("");
  upload = null;
  setBusy("uploading", true);
  $("observed-frames").disabled = true;
  $("clear-observed").hidden = true;
  $("observed-info").textContent = "reading…";
  try {
    if (file.size > info.limits.max_upload_bytes) {
      throw new Error(`upload: over the limit of ${info.limits.max_upload_bytes / 2 ** 20} MiB`);
    }
    const answer = await api("/api/upload", { method: "POST", body: file });
    if (mine !== uploading) return;
    upload = answer;
    const frames = $("observed-frames");
    frames.disabled = false;
    frames.max = upload.frames;
    frames.value = Math.min(upload.frames, Math.round(info.fps));
    $("clear-observed").hidden = false;
    $("observed-info").textContent = `${upload.kind}: ${upload.frames} frames at ${info.fps} fps`;
  } catch (err) {
    if (mine !== uploading) return;
    $("observed-file").value = "";
    $("observed-info").textContent = "";
    showError(err.message);
  } finally {
    if (mine === uploading) setBusy("uploading", false);
  }
}

function clearUpload() {
  uploading++;
  upload = null;
  setBusy("uploading", false);
  $("observed-file").value = "";
  $("observed-frames").disabled = true;
  $("clear-observed").hidden = true;
  $("observed-info").textContent = "";
}

async function start() {
  try {
    info = await api("/api/info");
  } catch (err) {
    showError(`cannot reach the server: ${err.message}`);
    setState("error");
    return;
  }
  const seconds = Math.round(info.trained_seconds * 10) / 10;
  actionRow(info.actions[0], seconds);
  $("model-info").textContent =
    `${info.actions.length} actions at ${info.fps} fps; trained on ${seconds} s crops`;
  $("limits").textContent =
    `Up to ${info.limits.max_actions} actions, ${info.limits.max_seconds} s in all ` +
    `(longer than ${seconds} s is generated in sliding windows).`;
  $("num-samples").max = info.limits.max_samples;
  if (!info.style_guidance) {
    $("guidance-style").disabled = true;
    $("guidance-style").title = info.styles.length
      ? "this prior was trained without style_dropout"
      : "this prior has no styles";
  }
  if (!info.guidance) {
    $("guidance").disabled = true;
    $("guidance").title = "this prior was trained without cond_dropout";
  }
  $("add-action").addEventListener("click", () => actionRow(info.actions[0], seconds));
  $("form").addEventListener("submit", generate);
  $("observed-file").addEventListener("change", sendUpload);
  $("clear-observed").addEventListener("click", clearUpload);
  setState("ready");
}

start();
