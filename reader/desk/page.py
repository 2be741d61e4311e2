"""The desk's page: one HTML file, its style sheet and its script, served as they are (no build step).

The script opens the server-sent event stream first and (re)loads the alarm list each time the stream
(re)opens, so nothing that arrives in between is missed; every text goes in through `textContent`.
"""

HTML = """<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>DroneLight rescue desk</title>
<link rel="stylesheet" href="/desk.css">
<script src="/desk.js" defer></script>
</head>
<body>
<header>
  <h1>DroneLight rescue desk</h1>
  <span id="live" class="live off" title="live updates from the desk">connecting</span>
  <span id="unacked" class="unacked"></span>
  <form id="ackform" autocomplete="off" onsubmit="return false">
    <label>your name <input id="who" size="12" placeholder="e.g. Anna"></label>
    <label>desk token <input id="token" type="password" size="12"></label>
  </form>
</header>
<section id="stations-panel">
  <h2>Stations</h2>
  <div id="stations"><p class="empty">no station heard yet</p></div>
</section>
<section id="alarms-panel">
  <div class="toolbar">
    <h2>Alarms <span id="count" class="count"></span></h2>
    <label>station <select id="station-filter"><option value="">all</option></select></label>
    <label>rule <select id="rule-filter"><option value="">all</option></select></label>
  </div>
  <div id="alarms"><p class="empty">no alarm yet</p></div>
</section>
</body>
</html>
"""

CSS = """
:root { --bg:#0f1720; --panel:#17212c; --line:#2a3a4a; --text:#e6edf3; --dim:#8b9bab;
        --red:#ff5a4f; --amber:#ffb43d; --green:#3ccf7a; --grey:#6b7a89; }
* { box-sizing: border-box; }
body { margin:0; background:var(--bg); color:var(--text); font:14px/1.4 system-ui, sans-serif; }
header { display:flex; align-items:center; gap:16px; padding:10px 18px; background:#0a1016;
         border-bottom:1px solid var(--line); flex-wrap:wrap; }
h1 { font-size:18px; margin:0; letter-spacing:.02em; }
h2 { font-size:15px; margin:0 0 8px 0; color:var(--dim); font-weight:600; }
#ackform { margin-left:auto; display:flex; gap:12px; color:var(--dim); }
input, select { background:var(--panel); color:var(--text); border:1px solid var(--line); border-radius:4px;
                padding:3px 6px; font:inherit; }
.live { padding:2px 8px; border-radius:10px; font-size:12px; }
.live.on { background:#123d26; color:var(--green); }
.live.off { background:#3d1512; color:var(--red); }
.unacked { color:var(--red); font-weight:600; }
section { padding:12px 18px; }
#stations { display:flex; gap:10px; flex-wrap:wrap; }
.station { background:var(--panel); border:1px solid var(--line); border-left:4px solid var(--grey);
           border-radius:6px; padding:6px 12px; min-width:180px; cursor:pointer; }
.station.alive { border-left-color:var(--green); }
.station.silent { border-left-color:var(--red); }
.station .name { font-weight:600; }
.station .state { font-size:12px; text-transform:uppercase; letter-spacing:.05em; margin-left:6px; }
.station.alive .state { color:var(--green); } .station.silent .state { color:var(--red); }
.station.stopped .state { color:var(--grey); }
.station .meta { color:var(--dim); font-size:12px; }
.toolbar { display:flex; align-items:baseline; gap:16px; color:var(--dim); }
.toolbar h2 { margin-right:auto; }
.count { font-weight:400; }
#alarms { display:flex; flex-direction:column; gap:10px; margin-top:6px; }
.alarm { display:flex; gap:14px; background:var(--panel); border:1px solid var(--line);
         border-left:5px solid var(--red); border-radius:6px; padding:10px; }
.alarm.acked { border-left-color:var(--grey); opacity:.85; }
.alarm.fresh { animation: flash 1.5s ease-out; }
@keyframes flash { from { background:#4a1d1a; } to { background:var(--panel); } }
.evidence { width:180px; height:120px; flex:none; background:#000; border-radius:4px; overflow:hidden;
            display:flex; align-items:center; justify-content:center; color:var(--dim); font-size:12px; }
.evidence img { width:100%; height:100%; object-fit:contain; }
.body { flex:1; min-width:0; }
.head { display:flex; align-items:baseline; gap:10px; }
.rule { background:var(--red); color:#fff; font-weight:700; padding:1px 8px; border-radius:4px; }
.alarm.acked .rule { background:var(--grey); }
.message { font-size:20px; font-weight:700; font-family:ui-monospace, monospace; }
.confidence { color:var(--dim); margin-left:auto; }
.meaning { color:var(--amber); font-size:15px; margin:2px 0; }
.updates { color:var(--grey); font-size:13px; font-style:italic; margin:2px 0; }
.meta { color:var(--dim); }
.ack { margin-top:6px; display:flex; gap:10px; align-items:center; }
.ack button { background:var(--red); color:#fff; border:0; border-radius:4px; padding:4px 12px; font:inherit;
              font-weight:600; cursor:pointer; }
.ack .done { color:var(--green); }
.ack .error { color:var(--amber); }
.empty { color:var(--dim); }
"""

JS = r"""
'use strict';
const RULES = ['SOS', 'HELP', 'V', 'X', 'N', 'Y', 'arrow'];
const desk = { alarms: new Map(), stations: [], clockOffset: 0, acknowledge: true, knownStations: new Set(),
               knownRules: new Set(RULES), loaded: false };
const $ = (id) => document.getElementById(id);

function el(tag, cls, text) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  if (text !== undefined && text !== null) e.textContent = text;
  return e;
}

function clock(t) {
  const d = new Date(t * 1000), now = new Date();
  const hms = d.toLocaleTimeString([], { hour12: false });
  return d.toDateString() === now.toDateString() ? hms : d.toLocaleDateString() + ' ' + hms;
}

function ago(t) {
  if (t === null || t === undefined) return 'never';
  const s = Math.max(0, Date.now() / 1000 + desk.clockOffset - t);
  if (s < 60) return Math.round(s) + ' s ago';
  if (s < 3600) return Math.round(s / 60) + ' min ago';
  return Math.round(s / 3600) + ' h ago';
}

function filters() {
  return { station: $('station-filter').value, rule: $('rule-filter').value };
}

function matches(a) {
  const f = filters();
  return (!f.station || a.station === f.station) && (!f.rule || a.rule === f.rule);
}

function syncOptions(select, values) {
  const have = new Set([...select.options].map((o) => o.value));
  [...values].sort().forEach((v) => {
    if (!have.has(v)) { const o = el('option', null, v); o.value = v; select.appendChild(o); }
  });
}

function remember(a) {
  desk.knownStations.add(a.station);
  desk.knownRules.add(a.rule);
}

function alarmCard(a, fresh) {
  const card = el('article', 'alarm' + (a.acked_by ? ' acked' : '') + (fresh ? ' fresh' : ''));
  card.dataset.id = a.id; card.dataset.station = a.station; card.dataset.rule = a.rule;
  const ev = el('div', 'evidence');
  if (a.evidence) {
    const img = el('img'); img.src = '/evidence/' + encodeURIComponent(a.id); img.alt = 'evidence of ' + a.message;
    const link = el('a'); link.href = img.src; link.target = '_blank'; link.appendChild(img);
    ev.appendChild(link);
  } else {
    ev.appendChild(el('span', 'no-evidence', 'no evidence'));
  }
  const body = el('div', 'body');
  const head = el('div', 'head');
  head.appendChild(el('span', 'rule', a.rule));
  head.appendChild(el('span', 'message', a.message));
  head.appendChild(el('span', 'confidence', 'confidence ' + Math.round(a.confidence * 100) + ' %'));
  body.appendChild(head);
  if (a.meaning) body.appendChild(el('div', 'meaning', a.meaning));
  if (a.updates) body.appendChild(el('div', 'updates', 'update of alarm ' + a.updates.slice(0, 8)
    + ': the message was read further'));
  const meta = el('div', 'meta');
  meta.appendChild(document.createTextNode('station '));
  meta.appendChild(el('b', 'station-name', a.station));
  meta.appendChild(document.createTextNode(' \u00b7 received ' + clock(a.received) + ' \u00b7 '
    + a.time.toFixed(1) + ' s into the video'));
  body.appendChild(meta);
  const ack = el('div', 'ack');
  if (a.acked_by) {
    ack.appendChild(el('span', 'done', 'acknowledged by ' + a.acked_by + ' at ' + clock(a.acked_at)));
  } else {
    const b = el('button', 'ack-button', 'Acknowledge');
    b.type = 'button';
    b.addEventListener('click', () => acknowledge(a.id, card));
    ack.appendChild(b);
    ack.appendChild(el('span', 'error'));
  }
  body.appendChild(ack);
  card.appendChild(ev); card.appendChild(body);
  return card;
}

function renderAlarms(freshId) {
  const box = $('alarms');
  const list = [...desk.alarms.values()].filter(matches).sort((x, y) => y.received - x.received);
  box.replaceChildren(...list.map((a) => alarmCard(a, a.id === freshId)));
  if (!list.length) box.appendChild(el('p', 'empty', desk.alarms.size ? 'no alarm matches the filter' : 'no alarm yet'));
  $('count').textContent = list.length ? '(' + list.length + ')' : '';
  const open = [...desk.alarms.values()].filter((a) => !a.acked_by).length;
  $('unacked').textContent = open ? open + ' not acknowledged' : '';
  document.title = (open ? '(' + open + ') ' : '') + 'DroneLight rescue desk';
  syncOptions($('station-filter'), desk.knownStations);
  syncOptions($('rule-filter'), desk.knownRules);
}

function renderStations() {
  const box = $('stations');
  if (!desk.stations.length) { box.replaceChildren(el('p', 'empty', 'no station heard yet')); return; }
  box.replaceChildren(...desk.stations.map((s) => {
    const c = el('div', 'station ' + s.state);
    c.dataset.station = s.station; c.dataset.state = s.state;
    c.title = 'show only this station\u2019s alarms';
    const top = el('div');
    top.appendChild(el('span', 'name', s.station));
    top.appendChild(el('span', 'state', s.state));
    c.appendChild(top);
    c.appendChild(el('div', 'meta seen', 'last seen ' + ago(s.last_seen)));
    c.appendChild(el('div', 'meta today', s.alarms_today + ' alarm' + (s.alarms_today === 1 ? '' : 's') + ' today'));
    c.addEventListener('click', () => { $('station-filter').value = s.station; changed(); });
    return c;
  }));
}

function upsert(a, fresh) {
  remember(a);
  desk.alarms.set(a.id, a);
  renderAlarms(fresh ? a.id : null);
}

async function getJSON(url) {
  const r = await fetch(url, { cache: 'no-store' });
  if (!r.ok) throw new Error(url + ': ' + r.status);
  return r.json();
}

async function loadAll() {
  const f = filters(), q = new URLSearchParams({ limit: '500' });
  if (f.station) q.set('station', f.station);
  if (f.rule) q.set('rule', f.rule);
  const [info, alarms, stations] = await Promise.all([getJSON('/api/info'), getJSON('/api/alarms?' + q),
                                                       getJSON('/api/stations')]);
  desk.acknowledge = info.acknowledge;
  const tok = $('token');
  tok.disabled = !info.acknowledge;
  tok.placeholder = info.acknowledge ? '' : 'read-only desk';
  tok.title = info.acknowledge ? 'the token the desk was started with' : 'the desk was started without a token';
  info.rules.forEach((r) => desk.knownRules.add(r));
  desk.alarms = new Map(alarms.alarms.map((a) => [a.id, a]));
  alarms.alarms.forEach(remember);
  setStations(stations);
  renderAlarms(null);
  desk.loaded = true;
  document.body.dataset.loaded = 'yes';
}

function setStations(s) {
  desk.clockOffset = s.now - Date.now() / 1000;
  desk.stations = s.stations;
  s.stations.forEach((x) => desk.knownStations.add(x.station));
  renderStations();
}

async function acknowledge(id, card) {
  const who = $('who').value.trim(), token = $('token').value;
  const err = card.querySelector('.ack .error');
  if (!who) { err.textContent = 'type your name first'; $('who').focus(); return; }
  localStorage.setItem('desk-who', who);
  sessionStorage.setItem('desk-token', token);
  const headers = { 'Content-Type': 'application/json' };
  if (token) headers['X-Desk-Token'] = token;
  try {
    const r = await fetch('/api/alarms/' + encodeURIComponent(id) + '/ack',
                          { method: 'POST', headers, body: JSON.stringify({ by: who }) });
    const body = await r.json();
    if (!r.ok) { err.textContent = 'refused: ' + (body.error || r.status); return; }
    upsert(body, false);
  } catch (e) {
    err.textContent = 'the desk did not answer';
  }
}

function changed() {
  const f = filters(), q = new URLSearchParams();
  if (f.station) q.set('station', f.station);
  if (f.rule) q.set('rule', f.rule);
  history.replaceState(null, '', q.toString() ? '?' + q : location.pathname);
  loadAll().catch(() => {});
}

function setLive(on) {
  const l = $('live');
  l.className = 'live ' + (on ? 'on' : 'off');
  l.textContent = on ? 'live' : 'reconnecting';
  document.body.dataset.live = on ? 'yes' : 'no';
}

function connect() {
  const es = new EventSource('/events');
  es.addEventListener('hello', () => { setLive(true); loadAll().catch(() => setLive(false)); });
  es.addEventListener('alarm', (e) => upsert(JSON.parse(e.data), true));
  es.addEventListener('ack', (e) => upsert(JSON.parse(e.data), false));
  es.addEventListener('stations', (e) => setStations(JSON.parse(e.data)));
  es.onerror = () => setLive(false);
}

window.addEventListener('DOMContentLoaded', () => {
  const params = new URLSearchParams(location.search);
  for (const [key, id] of [['station', 'station-filter'], ['rule', 'rule-filter']]) {
    const v = params.get(key);
    if (v) { const s = $(id); const o = el('option', null, v); o.value = v; s.appendChild(o); s.value = v; }
  }
  $('who').value = localStorage.getItem('desk-who') || '';
  $('token').value = sessionStorage.getItem('desk-token') || '';
  $('station-filter').addEventListener('change', changed);
  $('rule-filter').addEventListener('change', changed);
  setInterval(renderStations, 1000);
  connect();
});
"""
