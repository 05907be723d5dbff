//! Inputs the subcommands share: the boundary-layer source packing named by the config.

use crate::error::Error;
use protocol::packing::Packing;
use run_config::NetworkConfig;
use std::path::Path;

/// The boundary-layer source packing, `[network] boundary_layer_packing`, resolved against the
/// directory of the config file `config`; `None` without a boundary layer or without the key.
pub fn boundary_layer_packing(
    config: Option<&Path>,
    cfg: &NetworkConfig,
) -> Result<Option<Packing>, Error> {
    if !cfg.boundary_layer || cfg.boundary_layer_packing.is_empty() {
        return Ok(None);
    }
    let given = Path::new(&cfg.boundary_layer_packing);
    let base = config.and_then(Path::parent).unwrap_or(Path::new(""));
    let path = base.join(given);
    if !path.exists() {
        let hint = if given.is_relative() {
            format!(
                " (a relative path is resolved against the config's directory {}; the orchestrator hands serve the copy of the config in the results directory, so use an absolute path there)",
                // A config named without a directory lives in the current one.
                if base.as_os_str().is_empty() { Path::new(".") } else { base }.display()
            )
        } else {
            String::new()
        };
        return Err(Error::BoundaryLayerPackingMissing {
            given: cfg.boundary_layer_packing.clone(),
            path,
            hint,
        });
    }
    Packing::read(&path)
        .map(Some)
        .map_err(|e| Error::packing("boundary-layer packing", path, e))
}
