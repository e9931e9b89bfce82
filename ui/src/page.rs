//! The page: one HTML document with everything inlined (the page's own CSS and JS and the
//! vendored uPlot), so that one request with the token gives all of it. No build step.

const HTML: &str = include_str!("../assets/index.html");
const CSS: &str = include_str!("../assets/app.css");
const JS: &str = include_str!("../assets/app.js");
const UPLOT_JS: &str = include_str!("../assets/vendor/uplot/uPlot.iife.min.js");
const UPLOT_CSS: &str = include_str!("../assets/vendor/uplot/uPlot.min.css");

/// The page for a session with `token` (read-only: without controls) of `instance`.
pub(crate) fn html(token: &str, read_only: bool, instance: &str) -> String {
    // The token is 32 hex digits and the instance name is [A-Za-z0-9_-]: nothing to escape.
    let config = format!(
        "window.HIL = {{token: \"{token}\", readOnly: {read_only}, instance: \"{instance}\"}};"
    );
    HTML.replace("/*UPLOT_CSS*/", UPLOT_CSS)
        .replace("/*APP_CSS*/", CSS)
        .replace("/*CONFIG*/", &config)
        .replace("/*UPLOT_JS*/", UPLOT_JS)
        .replace("/*APP_JS*/", JS)
        .replace("{{INSTANCE}}", instance)
}
