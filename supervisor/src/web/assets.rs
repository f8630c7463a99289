//! The pages and their scripts, compiled into `dexctl` from
//! `supervisor/web/` (no build step, nothing fetched at run time: the pages
//! work offline and on a lab network without Internet access).

/// The console (`/`).
pub const CONSOLE_HTML: &str = include_str!("../../web/console.html");
/// The touch page (`/touch`).
pub const TOUCH_HTML: &str = include_str!("../../web/touch.html");

/// The files under `/assets/`: name, MIME type, contents.
const ASSETS: &[(&str, &str, &str)] = &[
    (
        "style.css",
        "text/css; charset=utf-8",
        include_str!("../../web/style.css"),
    ),
    (
        "common.js",
        "text/javascript; charset=utf-8",
        include_str!("../../web/common.js"),
    ),
    (
        "osc.js",
        "text/javascript; charset=utf-8",
        include_str!("../../web/osc.js"),
    ),
    (
        "console.js",
        "text/javascript; charset=utf-8",
        include_str!("../../web/console.js"),
    ),
    (
        "touch.js",
        "text/javascript; charset=utf-8",
        include_str!("../../web/touch.js"),
    ),
];

/// The MIME type and contents of asset `name`.
pub fn asset(name: &str) -> Option<(&'static str, &'static str)> {
    ASSETS
        .iter()
        .find(|(n, _, _)| *n == name)
        .map(|&(_, mime, body)| (mime, body))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_asset_a_page_loads_is_served() {
        for page in [CONSOLE_HTML, TOUCH_HTML] {
            for part in page.split("/assets/").skip(1) {
                let name: String = part
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
                    .collect();
                assert!(
                    asset(&name).is_some(),
                    "a page loads /assets/{name}, which is not served"
                );
            }
        }
        assert!(asset("../Cargo.toml").is_none());
    }
}
