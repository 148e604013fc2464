//! The offline calibration page of `eeltrack calibrate --page`: one self-contained HTML file
//! (the video's background frame inline, no network) on which the user clicks the layout's
//! markers in order; the page writes the finished calibration TOML to copy.
//!
//! Invariant: the TOML the page writes is a calibration file `Calibration::from_toml`
//! loads — `units = "m"`, one `[[point]]` per clicked marker with the click's pixel in
//! OpenCV's convention (pixel centres at integers) and the layout's world position in metres,
//! the layout's `image_up` and `[pool] outline` when it has them.

use crate::vision::layout::Layout;
use base64::Engine;

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The page for `png` (the frame to click on) and `layout`.
pub fn page(png: &[u8], layout: &Layout, video_name: &str) -> String {
    let b64 = base64::engine::general_purpose::STANDARD.encode(png);
    let data = serde_json::json!({
        "video": video_name,
        "image_up": layout.image_up.map(|u| u.as_str()),
        "points": layout.points.iter().map(|p| serde_json::json!({
            "name": p.name, "world": p.world_m,
        })).collect::<Vec<_>>(),
        "outline": layout.outline_m,
    });
    // Inside <script>: no "</" may close it early.
    let json = data.to_string().replace("</", "<\\/");
    format!(
        r#"<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<title>Calibrate {title}</title>
<style>
body {{ font-family: sans-serif; margin: 1em; }}
#stage {{ position: relative; display: inline-block; cursor: crosshair; }}
#frame {{ display: block; image-rendering: pixelated; }}
#marks {{ position: absolute; left: 0; top: 0; pointer-events: none; }}
#toml {{ width: 100%; max-width: 60em; height: 18em; font-family: monospace; }}
#prompt {{ font-size: 1.1em; }}
</style></head>
<body>
<h1>Calibrate {title}</h1>
<p>Click the centre of every marker of the layout, in the order asked. <em>Skip</em> a marker
you cannot see (at least 4 are needed; 5 or more let <code>eeltrack process</code> check the
calibration). <code>eeltrack process</code> refines each click to the centre of the dark
marker under it.</p>
<p id="prompt"></p>
<p><label>Zoom <select id="zoom"><option>1</option><option>2</option><option>3</option><option>4</option></select></label>
<button id="skip">Skip this marker</button> <button id="undo">Undo</button>
<button id="copy">Copy the TOML</button></p>
<div id="stage"><img id="frame" alt="the video's first seconds" src="data:image/png;base64,{b64}"><canvas id="marks"></canvas></div>
<p>Save this as <code>{calib}</code> beside the video:</p>
<textarea id="toml" readonly></textarea>
<script id="layout" type="application/json">{json}</script>
<script>
(function () {{
  const layout = JSON.parse(document.getElementById('layout').textContent);
  const img = document.getElementById('frame');
  const marks = document.getElementById('marks');
  const prompt = document.getElementById('prompt');
  const out = document.getElementById('toml');
  const clicks = []; // per layout point in order: [u, v] or null (skipped)
  const fmt = (v, d) => v.toFixed(d);
  function toml() {{
    const lines = ['# Pool reference points: pixel = [u, v] (px), world = [x, y] (m)',
      '# Clicked on the page of `eeltrack calibrate --page` for ' + layout.video + '.',
      'units = "m"'];
    if (layout.image_up) lines.push('image_up = ' + JSON.stringify(layout.image_up));
    clicks.forEach((c, i) => {{
      if (!c) return;
      const p = layout.points[i];
      lines.push('', '[[point]]', 'name = ' + JSON.stringify(p.name),
        'pixel = [' + fmt(c[0], 3) + ', ' + fmt(c[1], 3) + ']',
        'world = [' + fmt(p.world[0], 6) + ', ' + fmt(p.world[1], 6) + ']');
    }});
    if (layout.outline) {{
      lines.push('', '[pool]', 'outline = [' + layout.outline.map(
        q => '[' + fmt(q[0], 6) + ', ' + fmt(q[1], 6) + ']').join(', ') + ']');
    }}
    return lines.join('\n') + '\n';
  }}
  function draw() {{
    const r = img.getBoundingClientRect();
    marks.width = r.width; marks.height = r.height;
    const s = r.width / img.naturalWidth;
    const g = marks.getContext('2d');
    g.clearRect(0, 0, marks.width, marks.height);
    g.font = '13px sans-serif';
    clicks.forEach((c, i) => {{
      if (!c) return;
      const x = (c[0] + 0.5) * s, y = (c[1] + 0.5) * s;
      g.strokeStyle = '#00e000'; g.fillStyle = '#00ff00'; g.lineWidth = 2;
      g.beginPath(); g.arc(x, y, 8, 0, 2 * Math.PI); g.stroke();
      g.fillText(layout.points[i].name, x + 10, y - 8);
    }});
    const n = clicks.length, total = layout.points.length;
    const got = clicks.filter(c => c).length;
    if (n < total) {{
      const p = layout.points[n];
      prompt.innerHTML = '';
      prompt.append('Marker ' + (n + 1) + ' of ' + total + ': click ');
      const b = document.createElement('b'); b.textContent = p.name; prompt.append(b);
      prompt.append(' (pool x = ' + p.world[0] + ' m, y = ' + p.world[1] + ' m).');
    }} else {{
      prompt.textContent = got >= 4 ? 'Done: ' + got + ' markers clicked. Copy the TOML below.'
        : 'Only ' + got + ' markers clicked: a calibration needs at least 4. Undo and click more.';
    }}
    const text = n >= total && got >= 4 ? toml() : '';
    out.value = text; out.textContent = text;
    document.body.dataset.clicked = String(got);
    document.body.dataset.complete = String(n >= total && got >= 4);
  }}
  img.addEventListener('click', e => {{
    if (clicks.length >= layout.points.length) return;
    const r = img.getBoundingClientRect();
    // The centre of the clicked CSS pixel in image pixels; OpenCV puts pixel centres at
    // integer coordinates (at zoom 1 a click on pixel k gives k).
    const u = (e.clientX - r.left + 0.5) * img.naturalWidth / r.width - 0.5;
    const v = (e.clientY - r.top + 0.5) * img.naturalHeight / r.height - 0.5;
    clicks.push([u, v]);
    draw();
  }});
  document.getElementById('skip').addEventListener('click', () => {{
    if (clicks.length < layout.points.length) {{ clicks.push(null); draw(); }}
  }});
  document.getElementById('undo').addEventListener('click', () => {{ clicks.pop(); draw(); }});
  document.getElementById('copy').addEventListener('click', () => {{
    out.select();
    if (navigator.clipboard) navigator.clipboard.writeText(out.value).catch(() => {{}});
    else document.execCommand('copy');
  }});
  document.getElementById('zoom').addEventListener('change', e => {{
    img.style.width = (img.naturalWidth * Number(e.target.value)) + 'px';
    draw();
  }});
  function start() {{
    draw();
    // For tests: #clicks=u,v;u,v;… (image pixels; "skip" skips) simulates the user's clicks.
    const m = /^#clicks=(.*)$/.exec(location.hash);
    if (!m) return;
    for (const c of decodeURIComponent(m[1]).split(';')) {{
      if (c === 'skip') {{ document.getElementById('skip').click(); continue; }}
      const [u, v] = c.split(',').map(Number);
      const r = img.getBoundingClientRect();
      img.dispatchEvent(new MouseEvent('click', {{ bubbles: true,
        clientX: r.left + (u + 0.5) * r.width / img.naturalWidth - 0.5,
        clientY: r.top + (v + 0.5) * r.height / img.naturalHeight - 0.5 }}));
    }}
  }}
  if (img.complete) start(); else img.addEventListener('load', start);
}})();
</script>
</body></html>
"#,
        title = escape(video_name),
        calib = escape(&format!(
            "{}{}",
            std::path::Path::new(video_name)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
            crate::names::CALIB_TOML
        )),
    )
}
