//! The reference scenes of the conventions, shipped in `configs/scenes/` and built in here, so
//! every tool reads the same files.

use crate::file::parse;
use crate::shape::Scene;
use pbt_model::ConfigError;

/// Name and text of each reference scene (the files in `configs/scenes/`).
pub const REFERENCE_SCENES: [(&str, &str); 5] = [
    ("free", include_str!("../../../../configs/scenes/free.toml")),
    (
        "tunnel",
        include_str!("../../../../configs/scenes/tunnel.toml"),
    ),
    (
        "table",
        include_str!("../../../../configs/scenes/table.toml"),
    ),
    (
        "cavity_compact",
        include_str!("../../../../configs/scenes/cavity_compact.toml"),
    ),
    (
        "cavity_open",
        include_str!("../../../../configs/scenes/cavity_open.toml"),
    ),
];

/// A reference scene by name (`free`, `tunnel`, `table`, `cavity_compact`, `cavity_open`).
pub fn reference(name: &str) -> Result<Scene, ConfigError> {
    let Some((_, text)) = REFERENCE_SCENES.iter().find(|(n, _)| *n == name) else {
        let known: Vec<&str> = REFERENCE_SCENES.iter().map(|(n, _)| *n).collect();
        return Err(ConfigError::Invalid {
            path: "configs/scenes".into(),
            line: None,
            unit: None,
            field: "scene".into(),
            reason: format!("no reference scene `{name}` (known: {})", known.join(", ")),
        });
    };
    parse(text, format!("configs/scenes/{name}.toml"))
}

/// The scene an arm config or a command line names: a reference scene by name (no `/`, no
/// `.toml`), else a scene file.
pub fn resolve(name: &str) -> Result<Scene, ConfigError> {
    if pbt_model::names_scene_file(name) || std::path::Path::new(name).is_file() {
        crate::load(name)
    } else {
        reference(name)
    }
}
