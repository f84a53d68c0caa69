//! Driver configuration: built-in defaults → the file given by `--config` → environment
//! variables `ONESHOT_<DRIVER>__<SECTION>__<KEY>` (the `config` crate).

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

/// A configuration that cannot be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file or a value is invalid; the message names the key.
    #[error("configuration ({source_desc}): {source}")]
    Load {
        /// File and environment prefix.
        source_desc: String,
        /// The `config` crate's error (it names the key).
        source: config::ConfigError,
    },
    /// The file given does not exist.
    #[error("configuration file '{0}' does not exist")]
    Missing(PathBuf),
}

/// Loads `T`: its `Default` (serialised), overlaid with `file` (TOML) and then with the
/// environment variables `ONESHOT_<DRIVER>__…` (`__` separates nested keys).
pub fn load<T>(driver_env: &str, file: Option<&Path>) -> Result<T, ConfigError>
where
    T: DeserializeOwned + serde::Serialize + Default,
{
    let prefix = format!("ONESHOT_{driver_env}");
    let desc = format!(
        "{}, environment {prefix}__*",
        file.map_or("defaults".to_string(), |f| f.display().to_string())
    );
    let err = |source| ConfigError::Load {
        source_desc: desc.clone(),
        source,
    };
    let defaults = config::Config::try_from(&T::default()).map_err(err)?;
    let mut b = config::Config::builder().add_source(defaults);
    if let Some(f) = file {
        if !f.is_file() {
            return Err(ConfigError::Missing(f.to_path_buf()));
        }
        b = b.add_source(config::File::from(f).format(config::FileFormat::Toml));
    }
    b = b.add_source(
        config::Environment::with_prefix(&prefix)
            .prefix_separator("__")
            .separator("__")
            .try_parsing(true),
    );
    b.build().map_err(err)?.try_deserialize().map_err(err)
}
