//! Prints the arm joints of the project's URDF as generated from
//! `arm_bridge::puma560`, or with `--write` puts them into the model file
//! (`models/dexhand_puma560.urdf` under the project's root, or the file
//! given after `--write`), replacing the generated block.

use arm_bridge::puma560::urdf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    match args.next().as_deref() {
        None => {
            print!("{}", urdf::arm_joints());
            Ok(())
        }
        Some("--write") => {
            let path = args.next().map_or_else(
                || kinematics::project_path("models/dexhand_puma560.urdf"),
                std::path::PathBuf::from,
            );
            let model =
                std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
            let out = urdf::regenerate(&model).ok_or_else(|| {
                format!(
                    "{}: no generated arm block (a line {:?} … {:?})",
                    path.display(),
                    urdf::BEGIN.trim(),
                    urdf::END.trim()
                )
            })?;
            std::fs::write(&path, out).map_err(|e| format!("{}: {e}", path.display()))?;
            eprintln!("wrote the arm joints into {}", path.display());
            Ok(())
        }
        Some(other) => {
            Err(format!("unknown argument {other:?}; usage: arm_urdf [--write [MODEL]]").into())
        }
    }
}
