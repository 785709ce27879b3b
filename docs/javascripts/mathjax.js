// MathJax's configuration for the pages' maths (pymdownx.arithmatex, generic mode): it typesets only
// what arithmatex marked, \( \) inline and \[ \] displayed. MathJax itself is served by the site
// (assets/mathjax/, copied at build time by docs/mathjax_assets.py), so no page needs the network.
window.MathJax = {
  tex: {
    inlineMath: [["\\(", "\\)"]],
    displayMath: [["\\[", "\\]"]],
    processEscapes: true,
    processEnvironments: true,
  },
  options: {
    ignoreHtmlClass: ".*|",
    processHtmlClass: "arithmatex",
  },
};
