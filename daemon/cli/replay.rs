pub fn replay(
    _: &std::path::Path,
    _: &std::path::Path,
    _: bool,
    _: bool,
) -> Result<(), super::CliError> {
    Err(super::CliError::Other("replay is being built".into()))
}
