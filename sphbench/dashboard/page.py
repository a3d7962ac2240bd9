"""The dashboard's one page: plotly.js draws what /api/live returns, every few seconds, and the
stability, the time base and the outliers from /api/summary (the analysis itself), every half
minute."""

PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="sphbench-confirm" content="{{CONFIRM}}">
<title>sphbench watch: {{FILE}}</title>
<script src="/plotly.min.js"></script>
<style>
 body { font-family: system-ui, sans-serif; margin: 1em 2em; color: #222; }
 h1 { font-size: 1.3em; margin: 0 0 .3em 0; }
 #status { font-size: 1.05em; margin-bottom: .6em; }
 .badge { padding: .1em .5em; border-radius: .3em; color: #fff; }
 .live { background: #2a7; } .done { background: #777; } .dead { background: #c63; }
 .grid { display: grid; grid-template-columns: 1fr 1fr; gap: .6em; }
 .plot { height: 300px; border: 1px solid #ddd; }
 table { border-collapse: collapse; font-size: .85em; }
 td, th { border-bottom: 1px solid #eee; padding: .15em .6em; text-align: left; vertical-align: top; }
 .cols { display: grid; grid-template-columns: 1fr 1fr; gap: 1em; margin-top: .8em; }
</style></head>
<body>
<h1>sphbench watch &mdash; <code>{{FILE}}</code></h1>
<div id="status">loading&hellip;</div>
<div id="operator" style="display:none; margin:.4em 0; padding:.5em; background:#fff3cd;
 border:1px solid #e0c060"><b>Turn the bench</b> to position <code id="next"></code>, then
 <button id="turned">the bench is turned</button></div>
<div class="grid">
 <div id="rate" class="plot"></div><div id="error" class="plot"></div>
 <div id="stability" class="plot"></div><div id="histogram" class="plot"></div>
 <div id="drive" class="plot"></div><div id="temperature" class="plot" style="display:none"></div>
 <div id="timebase" class="plot" style="display:none"></div>
</div>
<div class="cols">
 <div><h2>Run</h2><table id="meta"></table></div>
 <div><h2>Events</h2><div id="outliers"></div><table id="events"></table></div>
</div>
<script>
const L = (title, x, y, extra) => Object.assign({title: {text: title}, margin: {t: 40, l: 70, r: 20, b: 45},
  xaxis: {title: {text: x}}, yaxis: {title: {text: y}}}, extra || {});
const C = {displayModeBar: false, responsive: true};
function mark(id, n) { document.getElementById(id).dataset.points = n; }
// every string from the file is text, never markup
function esc(s) { return String(s).replace(/[&<>"']/g, c => ({'&': '&amp;', '<': '&lt;', '>': '&gt;',
  '"': '&quot;', "'": '&#39;'}[c])); }
const num = (v) => (typeof v === 'number' && isFinite(v)) ? v : NaN;
// the stability is the analysis' own (/api/summary): the steady segment of a sweep, never
// across drive steps, the same numbers as `sphbench analyze`; fetched every half minute
const SUMMARY_EVERY_MS = 30000;
let lastSummary = -1e12;
async function summary() {
  let j;
  try { j = await (await fetch('/api/summary')).json(); } catch (e) { return; }
  timebase(j);
  const st = j.stability;
  if (!st) return;
  const tau = [], tr = [];
  const pick = (dev) => st.tau_s.map((t, i) => [t, dev.value[i], dev.lo[i], dev.hi[i]])
    .filter(r => r[1] !== null);
  for (const [name, key] of [['ADEV', 'adev'], ['MDEV', 'mdev'], ['HDEV', 'hdev']]) {
    const r = pick(st[key]);
    tr.push({x: r.map(q => q[0]), y: r.map(q => q[1]), mode: 'lines+markers', name: name,
      error_y: {type: 'data', symmetric: false, array: r.map(q => q[3] - q[1]),
                arrayminus: r.map(q => q[1] - q[2])}});
  }
  if (st.tick_floor) tr.push({x: st.tau_s, y: st.tick_floor, mode: 'lines', name: 'counter tick',
    line: {dash: 'dash', color: '#666'}});
  // where a frequency drift is most of the ADEV (as analyze's table says: read the HDEV)
  const dr = st.tau_s.map((t, i) => [t, st.adev.value[i]])
    .filter((r, i) => (st.drift_dominated || [])[i] && r[1] !== null);
  if (dr.length) tr.push({x: dr.map(q => q[0]), y: dr.map(q => q[1]), mode: 'markers',
    name: 'drift is most of the ADEV: read HDEV',
    marker: {symbol: 'square-open', size: 12, color: '#9467bd'}});
  const as = j.in_progress ? ' (run in progress: as of the last analysis)' : '';
  Plotly.react('stability', tr,
    L('Stability, as sphbench analyze' + as, 'tau (s)', 'sigma_y(tau)',
      {xaxis: {type: 'log', title: {text: 'tau (s)'}},
       // powers of ten, not SI prefixes: a fractional frequency of 10 u would read as a unit
       yaxis: {type: 'log', title: {text: 'sigma_y(tau)'}, exponentformat: 'power'}}), C);
  mark('stability', tr[0].x.length);
  const o = j.outliers || {count: 0, list: []};
  document.getElementById('outliers').innerHTML = o.count ?
    `${o.count} outlier(s) left out of the fits: ` + o.list.slice(0, 20).map(q =>
      `${(q.time_s / 3600).toFixed(4)} h (${(q.displacement_s * 1e3).toFixed(3)} ms)`).join(', ') : '';
}
// the counter against the GPS 1 PPS: its offset (ppm) over each knot interval of the map
function timebase(j) {
  const tb = j.timebase;
  if (!tb) return;
  const el = document.getElementById('timebase');
  el.style.display = '';
  if (tb.source !== 'gps-pps') {
    Plotly.react('timebase', [], L('Time base: the DS3231 alone', '', '', {
      xaxis: {visible: false}, yaxis: {visible: false},
      annotations: [{text: 'No 1 PPS in this run: every rate is relative to the DS3231,<br>' +
        `within its datasheet's +-${tb.systematic_ppm} ppm (a systematic, not in the ` +
        'uncertainties).<br>Wire a GPS receiver to D2 for true seconds (docs/firmware.md).',
        showarrow: false, xref: 'paper', yref: 'paper', x: 0.5, y: 0.5, font: {size: 13}}]}), C);
    mark('timebase', 0);
    return;
  }
  const f = tb.frequency_ppm || [];
  Plotly.react('timebase', [{x: f.map(q => q.time_s / 3600), y: f.map(q => q.offset_ppm),
    mode: 'lines+markers', line: {shape: 'hv'}, name: 'DS3231 vs PPS'}],
    L(`Time base: DS3231 ${tb.offset_ppm.toFixed(4)} +- ${tb.offset_stderr_ppm.toFixed(4)} ppm ` +
      `against the GPS PPS<br><sub>256 s windows; ${tb.missing_edges} edges missing, ` +
      `${tb.glitches} glitches</sub>`, 'counter time (h)', 'offset (ppm, fast > 0)',
      {margin: {t: 60, l: 70, r: 20, b: 45}}), C);
  mark('timebase', f.length);
}
async function refresh() {
  let d;
  try { d = await (await fetch('/api/live')).json(); } catch (e) { return; }
  const s = d.status;
  const state = s.in_progress ? ['live', 'recording'] :
      (s.status === 'running' ? ['dead', 'not closed cleanly'] : ['done', s.status || '?']);
  const hours = (s.counter_time_s / 3600).toFixed(3);
  const faults = Object.entries(s.faults).map(([k, v]) => k + ' ' + v).join(', ') || 'none';
  document.getElementById('status').innerHTML =
    `<span class="badge ${state[0]}">${esc(state[1])}</span> counter time ${esc(hours)} h &middot; ` +
    `passages ${num(s.passages)} (missed ${num(s.missed)}, rejected ${num(s.rejected)}, ` +
    `pieces ${num(s.pieces)}) &middot; ` +
    `T* ${s.period_s ? (s.period_s * 1e3).toFixed(7) + ' ms' : 'n/a'} ` +
    `(${esc({'gps-pps': 'PPS seconds', 'ds3231': 'DS3231 seconds'}[s.period_timebase] ||
            'counter seconds, until the analysis')}` +
    `${s.period_spans_steps ? '; one fit across the steps, not one period' : ''}) &middot; ` +
    (d.temperature && d.temperature.last_c !== null ?
      `lab ${d.temperature.last_c.toFixed(2)} C &middot; ` : '') + `faults: ${esc(faults)}`;
  Plotly.react('rate', [{x: d.rate.t.map(t => t / 3600), y: d.rate.rate, mode: 'lines', name: 'rate'}],
    L('Rate, moving window of 256 periods', 'counter time (h)', 's/day (+ = slow)'), C);
  mark('rate', d.rate.t.length);
  Plotly.react('error', [{x: d.error.t.map(t => t / 3600), y: d.error.e, mode: 'lines', name: 'e_i'}],
    L('Time error e_i (paper fig. 29)', 'counter time (h)', 'e_i (s/day)'), C);
  mark('error', d.error.t.length);
  if (Date.now() - lastSummary > SUMMARY_EVERY_MS) { lastSummary = Date.now(); summary(); }
  const h = d.histogram;
  Plotly.react('histogram', [{x: h.ticks, y: h.count, type: 'bar', name: 'periods'}],
    L('Periods T_i', '', 'count',
      {xaxis: {dtick: 1, title: {text: 'counter ticks (one tick = 30.5 us)'}}}), C);
  mark('histogram', h.ticks.length);
  const th = d.drive.t.map(t => t / 3600);
  // current below, voltage above, each on its own axis: neither hides the other, and the
  // voltage's ticks carry the digits its small changes need
  Plotly.react('drive', [
    {x: th, y: d.drive.current_a.map(i => i * 1e3), name: 'current (mA)', line: {color: '#1f77b4'}},
    {x: th, y: d.drive.voltage_v, name: 'voltage (V)', yaxis: 'y2', line: {color: '#ff7f0e'}}],
    L('Drive', 'counter time (h)', 'current (mA)', {
      yaxis: {title: {text: 'current (mA)'}, domain: [0, 0.46], tickformat: '.6~g'},
      yaxis2: {title: {text: 'voltage (V)'}, domain: [0.54, 1], tickformat: '.6~g'}}), C);
  mark('drive', d.drive.t.length);
  const tp = d.temperature;
  if (tp) {
    const el = document.getElementById('temperature');
    el.style.display = '';
    Plotly.react('temperature', [{x: tp.t.map(t => t / 3600), y: tp.celsius, mode: 'lines',
      line: {shape: 'hv'}, name: 'DS3231'}],
      L(`Lab temperature: ${tp.last_c === null ? 'n/a' : tp.last_c.toFixed(2) + ' C'} ` +
        `(${tp.readings} readings` + (tp.unreadable ? `, ${tp.unreadable} unreadable)` : ')'),
        'counter time (h)', 'C'), C);
    mark('temperature', tp.t.length);
  }
  document.getElementById('meta').innerHTML = Object.entries(d.metadata).map(
    ([k, v]) => `<tr><th>${esc(k)}</th><td>${esc(typeof v === 'object' ? JSON.stringify(v) : v)}</td></tr>`).join('');
  document.getElementById('events').innerHTML = '<tr><th>t (h)</th><th>kind</th><th>detail</th></tr>' +
    d.events.slice().reverse().map(e => `<tr><td>${e[0] === null ? '?' : (e[0] / 3600).toFixed(4)}</td>` +
      `<td>${esc(e[1])}</td><td>${esc(e[2]).slice(0, 80)}</td></tr>`).join('');
  document.body.dataset.ready = '1';
}
// a position program waits for the operator: the button confirms the turn (acquire --watch,
// from this machine)
async function operator() {
  let o;
  try { o = await (await fetch('/api/operator')).json(); } catch (e) { return; }
  const el = document.getElementById('operator');
  el.style.display = o.awaiting ? '' : 'none';
  if (o.awaiting) document.getElementById('next').textContent = o.awaiting;
}
document.getElementById('turned').onclick = async () => {
  await fetch('/api/operator/confirm', {method: 'POST', headers: {'X-Sphbench-Confirm':
    document.querySelector('meta[name="sphbench-confirm"]').content}});
  operator();
};
refresh();
operator();
setInterval(refresh, 3000);
setInterval(operator, 3000);
</script>
</body></html>
"""
