// Render the maths that pymdownx.arithmatex (generic mode) leaves as \( ... \) and \[ ... \] in
// .arithmatex elements, with the KaTeX the site serves itself (assets/katex/). A formula KaTeX
// cannot parse shows as a red .katex-error element (which `make docs-check` counts), not as raw TeX.
// document$ is Material's page observable: it fires on the first load and on instant navigation.
document$.subscribe(({ body }) => {
  for (const el of body.querySelectorAll(".arithmatex")) {
    renderMathInElement(el, {
      delimiters: [
        { left: "\\(", right: "\\)", display: false },
        { left: "\\[", right: "\\]", display: true },
      ],
      throwOnError: false,
    });
  }
});
