"""The report page's fixed pieces: its stylesheet and the script that counts the pictures rendered.

:mod:`rip_cli.report.page` puts :data:`STYLE` in the page's head and :data:`RENDER_CHECK` at the
end of its body.
"""

#: Shown in the browser once every embedded picture has decoded; a test reads it.
RENDER_CHECK = """
<script>
window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.querySelectorAll("img.plot"));
  var ok = imgs.filter(function (im) { return im.complete && im.naturalWidth > 0; }).length;
  document.body.setAttribute("data-plots", ok + "/" + imgs.length);
  document.getElementById("render-status").textContent = ok + " of " + imgs.length + " plots rendered";
});
</script>
"""


STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: .2em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; margin-top: 2em; }
table { border-collapse: collapse; margin: .8em 0; font-variant-numeric: tabular-nums; }
th, td { border: 1px solid #ddd; padding: .25em .6em; text-align: right; }
th:first-child, td:first-child, td.t { text-align: left; }
th { background: #f3f3f3; }
.pass { color: #17702a; font-weight: 600; } .fail { color: #b00020; font-weight: 600; }
.caution { color: #8a5a00; font-weight: 600; }
.warn { color: #8a5a00; } code { background: #f4f4f4; padding: 0 .25em; }
img.plot { max-width: 100%; border: 1px solid #eee; }
.muted { color: #666; font-size: .9em; } ul.chain { list-style: none; padding-left: 1.2em; }
ul.chain li { margin: .3em 0; }
.summary { background: #f7f9fc; border: 1px solid #d8e0ea; border-radius: 6px; padding: .6em 1.2em; }
.summary li { margin: .35em 0; }
.verdict { font-size: 1.15em; padding: .3em .8em; border-radius: 4px; display: inline-block; margin: .3em 0; }
.verdict.pass { background: #e6f4ea; } .verdict.fail { background: #fde8ec; } .verdict.caution { background: #fff4e0; }
.warnings { border-left: 4px solid #e0a000; background: #fffaf0; padding: .4em 1em; }
"""
