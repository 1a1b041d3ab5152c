//! `flapfarm db create-reader-role [--db ADMIN_URL] [--role NAME] [--password-file F]`:
//! the least-privilege PostgreSQL login role the coordinator's Query service runs user
//! SQL as (`--query-db`), made by [`store::Store::create_reader_role`].
//!
//! It opens the store as `--db` (migrating it, so every documented table and view
//! exists), creates the role or brings an existing one back to least privilege, and
//! grants it SELECT on the documented tables and views, nothing else. Run it as a role
//! that may create roles and grant on the store's tables (the store's owner with
//! CREATEROLE, or a superuser); it is idempotent, and is run again after an upgrade that
//! adds or replaces views. Prints one line: how many relations the role may read.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use store::Store;
use store::roles::ReaderRole;

/// `flapfarm db` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Create (or bring back to least privilege) the PostgreSQL login role user SQL runs
    /// as: SELECT on the documented tables and views, nothing else.
    CreateReaderRole(ReaderArgs),
}

/// Arguments of `flapfarm db create-reader-role`.
#[derive(Debug, clap::Args)]
pub struct ReaderArgs {
    /// The store, as a role that may create roles and grant on its tables.
    #[arg(long, env = "FLAPFARM_DB", value_name = "URL")]
    pub db: String,
    /// The reader role's name.
    #[arg(long, default_value = "flapfarm_reader")]
    pub role: String,
    /// A file holding the role's password (one line); without it (and without
    /// `--password`) the password is left as it is.
    #[arg(long, value_name = "FILE", conflicts_with = "password")]
    pub password_file: Option<PathBuf>,
    /// The role's password; prefer $FLAPFARM_READER_PASSWORD or --password-file (a
    /// command line is visible to every user of the machine).
    #[arg(long, env = "FLAPFARM_READER_PASSWORD", hide_env_values = true)]
    pub password: Option<String>,
    /// Connections the role may hold at once (the coordinator's Query pool has 4).
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    pub connection_limit: u32,
    /// The role's own statement timeout, s (a bound even for clients that set none).
    #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(u64).range(1..=86_400))]
    pub statement_timeout_s: u64,
}

/// Run `flapfarm db`.
pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    match command {
        Command::CreateReaderRole(args) => create_reader_role(&args),
    }
}

fn create_reader_role(args: &ReaderArgs) -> anyhow::Result<ExitCode> {
    let password = read_password(args)?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let granted = rt.block_on(async {
        let store = Store::open(&args.db).await?;
        let granted = store
            .create_reader_role(&ReaderRole {
                name: &args.role,
                password: password.as_deref(),
                connection_limit: args.connection_limit,
                statement_timeout_ms: args.statement_timeout_s * 1000,
            })
            .await;
        store.close().await;
        granted
    })?;
    println!(
        "reader role {} may SELECT {granted} documented tables and views of {}, nothing else; \
         serve Query as it with --query-db (or [query] db)",
        args.role,
        store::redact_url(&args.db)
    );
    Ok(ExitCode::SUCCESS)
}

/// The password from `--password-file` or `--password` (`$FLAPFARM_READER_PASSWORD`),
/// if any.
fn read_password(args: &ReaderArgs) -> anyhow::Result<Option<String>> {
    let text = match &args.password_file {
        Some(p) => Some(
            std::fs::read_to_string(p)
                .with_context(|| format!("cannot read --password-file {}", p.display()))?,
        ),
        None => args.password.clone(),
    };
    let Some(text) = text else {
        return Ok(None);
    };
    let password = text.trim_end_matches(['\r', '\n']);
    if password.is_empty() || password.contains(['\0', '\n']) {
        anyhow::bail!("the reader role's password must be one non-empty line");
    }
    Ok(Some(password.to_string()))
}
