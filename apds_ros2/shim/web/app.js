// The APDS simulator's page: draws the track once (/ui/track), then polls /ui/state every
// POLL_MS and moves the AGV, fills the readout and the queue. Buttons POST /ui/<action>.
'use strict';

const POLL_MS = 100;
const SVG_NS = 'http://www.w3.org/2000/svg';
// The course window of the spec's Fig. 7 (782 x 634 px) in feet: ft = 0.763712 px + offset.
const FIG_WINDOW = [6.657, 18.349, 782 * 0.763712, 634 * 0.763712];
const HOUSE_COLOURS = { 1: '#ffe44d', 2: '#9bc53d', 3: '#4fc3f7' };
const HOUSE_SIZE = 22;   // ft

const $ = (id) => document.getElementById(id);

function el(tag, attrs, parent) {
  const node = document.createElementNS(SVG_NS, tag);
  for (const [k, v] of Object.entries(attrs || {})) node.setAttribute(k, v);
  if (parent) parent.appendChild(node);
  return node;
}

function pathOf(points) {
  return points.map((p, i) => (i ? 'L' : 'M') + p[0] + ' ' + p[1]).join(' ') + ' Z';
}

function viewBoxFor(track) {
  const [x0, y0, x1, y1] = track.bounds;
  const [fx, fy, fw, fh] = FIG_WINDOW;
  if (x0 >= fx && y0 >= fy && x1 <= fx + fw && y1 <= fy + fh) return FIG_WINDOW;
  const m = 60;
  return [x0 - m, y0 - 2 * m, x1 - x0 + 2 * m, y1 - y0 + 3 * m];
}

function drawTrack(track) {
  const svg = $('world');
  svg.setAttribute('viewBox', viewBoxFor(track).join(' '));
  const road = $('road');
  el('path', { d: pathOf(track.centre), class: 'road', 'stroke-width': track.width }, road);
  el('path', { d: pathOf(track.left), class: 'edge', id: 'edge-left' }, road);
  el('path', { d: pathOf(track.right), class: 'edge', id: 'edge-right' }, road);
  el('path', { d: pathOf(track.centre), class: 'centre', id: 'centreline' }, road);
  const places = $('places');
  for (const [n, h] of Object.entries(track.houses)) {
    const g = el('g', { class: 'house', id: 'house-' + n,
                        transform: `translate(${h.x} ${h.y})` }, places);
    const s = HOUSE_SIZE;
    el('polygon', { class: 'roof', points: `${-s / 2},${-s / 2} ${s / 2},${-s / 2} 0,${-s}` }, g);
    el('rect', { x: -s / 2, y: -s / 2, width: s, height: s,
                 fill: HOUSE_COLOURS[n] || '#ccc' }, g);
    const label = el('text', { class: 'label', x: -s / 2 - 4, y: 4, 'text-anchor': 'end' }, g);
    label.textContent = n;
  }
  const pk = track.pickup;
  el('circle', { class: 'pickup-mark', cx: pk.x, cy: pk.y, r: 45 }, places);
  const label = el('text', { class: 'label', x: pk.x + 24, y: pk.y + 4, id: 'pickup-label' },
                   places);
  label.textContent = 'Pickup Station';
}

function fmt(x, digits) {
  if (x === null || x === undefined || Number.isNaN(x)) return '-';
  const v = Number(x);
  return Number.isInteger(v) ? String(v) : v.toFixed(digits);
}

function showState(s) {
  const agv = $('agv');
  const deg = (s.theta || 0) * 180 / Math.PI;
  agv.setAttribute('transform', `translate(${s.x} ${s.y}) rotate(${deg})`);
  agv.dataset.x = s.x;
  agv.dataset.y = s.y;
  agv.dataset.theta = s.theta;
  agv.classList.toggle('loaded', s.carried !== null);
  $('time').textContent = Math.floor(s.time);
  $('vx').textContent = fmt(s.vx, 2);
  $('vy').textContent = fmt(s.vy, 2);
  $('omega').textContent = fmt(s.omega, 3);
  $('picked').textContent = s.carried === null ? 'None' : String(s.carried);
  $('algorithm').textContent = s.algorithm === 'FCFS' ? 'FIFO' : (s.algorithm || '?');
  $('algorithm').dataset.value = s.algorithm || '';
  $('queue-ids').textContent = s.queue.map((p) => p.id).join(', ');
  const body = $('queue');
  const rows = s.queue.map((p) => {
    const tr = document.createElement('tr');
    tr.dataset.id = p.id;
    if (p.id === s.carried) tr.className = 'carried';
    for (const v of [p.id, p.houseNumber, fmt(p.delivery_time, 1), fmt(p.deadline, 1),
                     `(${fmt(p.locationX, 1)}, ${fmt(p.locationY, 1)})`]) {
      const td = document.createElement('td');
      td.textContent = v;
      tr.appendChild(td);
    }
    return tr;
  });
  body.replaceChildren(...rows);
  const events = $('events');
  events.replaceChildren(...s.events.slice(-8).reverse().map((e) => {
    const li = document.createElement('li');
    li.textContent = `${fmt(e.time, 1)} s  ${e.kind}${e.id ? ' ' + e.id : ''}` +
      (e.text ? `: ${e.text}` : '');
    return li;
  }));
  const status = $('status');
  if (!s.sim.heard) {
    status.textContent = 'waiting for the simulator (no /time yet)';
    status.className = 'status bad';
  } else if (!s.sim.alive) {
    status.textContent = `the simulator has been silent for ${fmt(s.sim.silent_for, 1)} s`;
    status.className = 'status bad';
  } else {
    status.textContent = `simulator running; e(t) = ${fmt(s.e, 2)} ft; ` +
      `HTTP requests served: ${s.http.requests}`;
    status.className = 'status';
  }
}

async function poll() {
  try {
    const r = await fetch('/ui/state', { cache: 'no-store' });
    if (!r.ok) throw new Error('HTTP ' + r.status);
    showState(await r.json());
  } catch (err) {
    $('status').textContent = 'no connection to the simulator endpoint: ' + err.message;
    $('status').className = 'status bad';
  } finally {
    setTimeout(poll, POLL_MS);
  }
}

async function press(button) {
  button.disabled = true;
  try {
    const r = await fetch(button.dataset.action, { method: 'POST', cache: 'no-store' });
    const reply = await r.json();
    $('message').textContent = `${button.textContent}: ${reply.message || reply.error}`;
  } catch (err) {
    $('message').textContent = `${button.textContent}: failed (${err.message})`;
  } finally {
    button.disabled = false;
  }
}

async function start() {
  for (const b of document.querySelectorAll('button[data-action]')) {
    b.addEventListener('click', () => press(b));
  }
  try {
    const r = await fetch('/ui/track', { cache: 'no-store' });
    drawTrack(await r.json());
  } catch (err) {
    $('status').textContent = 'could not load the track: ' + err.message;
  }
  poll();
}

start();
