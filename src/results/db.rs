//! Which database, and opening it: the URL (`--db`, `SHAFTCAL_RESULTS_URL`, `[results] url`,
//! else `results.sqlite` in the output folder), the connection pool, and the migrations of
//! `migrations/`, which run on every open (a new database is created, an old one brought up to
//! date; several benches opening one PostgreSQL server at once take turns on its migration lock).

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Duration;

use sqlx::AnyPool;
use sqlx::any::AnyPoolOptions;
use sqlx::migrate::Migrator;

use super::ResultsError;
use crate::config::results::redact_url;

/// The environment variable that selects the results database (over the configuration's).
pub const URL_ENV: &str = "SHAFTCAL_RESULTS_URL";
/// The embedded default database's file name, in the output folder.
pub const DEFAULT_FILE: &str = "results.sqlite";

/// The schema's migrations, embedded at build time.
pub static MIGRATOR: Migrator = sqlx::migrate!();

/// The kind of server behind a URL.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// An SQLite file.
    Sqlite,
    /// A PostgreSQL server.
    Postgres,
}

/// A results database URL. Displayed with its password redacted.
#[derive(Clone, PartialEq, Eq)]
pub struct ResultsUrl {
    url: String,
    /// The SQLite file (its folder is created on open).
    file: Option<PathBuf>,
}

impl fmt::Display for ResultsUrl {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&redact_url(&self.url))
    }
}

impl fmt::Debug for ResultsUrl {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "ResultsUrl({self})")
    }
}

impl ResultsUrl {
    /// `postgres://…`, `postgresql://…` or `sqlite:PATH` (created when missing).
    pub fn parse(url: &str) -> Result<Self, ResultsError> {
        if url.starts_with("postgres://") || url.starts_with("postgresql://") {
            Ok(ResultsUrl {
                url: url.to_string(),
                file: None,
            })
        } else if let Some(rest) = url.strip_prefix("sqlite:") {
            let path = rest.strip_prefix("//").unwrap_or(rest);
            if path.is_empty() || path.starts_with('?') {
                return Err(ResultsError::BadUrl {
                    url: redact_url(url),
                });
            }
            let (file, query) = path.split_once('?').unwrap_or((path, "mode=rwc"));
            Ok(ResultsUrl {
                url: format!("sqlite:{file}?{query}"),
                file: Some(PathBuf::from(file)),
            })
        } else {
            Err(ResultsError::BadUrl {
                url: redact_url(url),
            })
        }
    }

    /// The SQLite file at `path`.
    pub fn sqlite_file(path: &Path) -> Self {
        // The driver percent-decodes the path.
        let mut enc = String::new();
        for c in path.display().to_string().chars() {
            match c {
                '%' => enc.push_str("%25"),
                '?' => enc.push_str("%3F"),
                '#' => enc.push_str("%23"),
                c => enc.push(c),
            }
        }
        ResultsUrl {
            url: format!("sqlite:{enc}?mode=rwc"),
            file: Some(path.to_path_buf()),
        }
    }

    /// The database a bench uses: `SHAFTCAL_RESULTS_URL` if set, else `configured`, else
    /// `results.sqlite` in `out_root`.
    pub fn resolve(configured: Option<&str>, out_root: &Path) -> Result<Self, ResultsError> {
        match std::env::var(URL_ENV) {
            Ok(u) if !u.trim().is_empty() => Self::parse(u.trim()),
            _ => match configured {
                Some(u) => Self::parse(u),
                None => Ok(Self::sqlite_file(&out_root.join(DEFAULT_FILE))),
            },
        }
    }

    /// The back end.
    pub fn backend(&self) -> Backend {
        if self.file.is_some() {
            Backend::Sqlite
        } else {
            Backend::Postgres
        }
    }

    /// The SQLite file, for `sqlite:` URLs.
    fn sqlite_path(&self) -> Option<&Path> {
        self.file.as_deref()
    }

    /// The URL as given to the driver (with its password).
    fn as_secret_str(&self) -> &str {
        &self.url
    }
}

/// An open results database with an up-to-date schema.
#[derive(Debug, Clone)]
pub struct ResultsDb {
    pub(super) pool: AnyPool,
    url: ResultsUrl,
}

impl ResultsDb {
    /// Connect (waiting at most `timeout` for the server) and migrate.
    pub async fn open(url: &ResultsUrl, timeout: Duration) -> Result<Self, ResultsError> {
        sqlx::any::install_default_drivers();
        if let Some(dir) = url.sqlite_path().and_then(Path::parent)
            && !dir.as_os_str().is_empty()
        {
            std::fs::create_dir_all(dir).map_err(|source| ResultsError::Write {
                path: dir.to_path_buf(),
                source,
            })?;
        }
        let pool = AnyPoolOptions::new()
            .max_connections(4)
            .acquire_timeout(timeout)
            .after_connect(|conn, _| {
                Box::pin(async move {
                    if conn.backend_name() == "SQLite" {
                        // Writers from several processes wait for each other instead of failing;
                        // WAL lets readers go on while one writes.
                        sqlx::Executor::execute(
                            &mut *conn,
                            "PRAGMA busy_timeout = 30000; PRAGMA journal_mode = WAL; PRAGMA foreign_keys = ON;",
                        )
                        .await?;
                    }
                    Ok(())
                })
            })
            .connect(url.as_secret_str())
            .await
            .map_err(|source| ResultsError::Open {
                url: url.to_string(),
                source,
            })?;
        // Two processes creating the same new SQLite file may race to the first migration (SQLite
        // has no migration lock): the loser finds it applied when it tries again.
        if let Err(first) = MIGRATOR.run(&pool).await {
            if url.backend() != Backend::Sqlite {
                return Err(ResultsError::Migrate {
                    url: url.to_string(),
                    source: first,
                });
            }
            MIGRATOR
                .run(&pool)
                .await
                .map_err(|source| ResultsError::Migrate {
                    url: url.to_string(),
                    source,
                })?;
        }
        Ok(ResultsDb {
            pool,
            url: url.clone(),
        })
    }

    /// The URL (displays redacted).
    pub fn url(&self) -> &ResultsUrl {
        &self.url
    }

    /// A statement error of this database.
    pub(super) fn err(&self) -> impl Fn(sqlx::Error) -> ResultsError + '_ {
        move |source| ResultsError::Query {
            url: self.url.to_string(),
            source,
        }
    }

    /// Close the pool (waits for connections to be returned).
    pub async fn close(&self) {
        self.pool.close().await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls() {
        let u = ResultsUrl::parse("sqlite:runs/results.sqlite").unwrap();
        assert_eq!(u.backend(), Backend::Sqlite);
        assert_eq!(u.sqlite_path(), Some(Path::new("runs/results.sqlite")));
        assert_eq!(u.as_secret_str(), "sqlite:runs/results.sqlite?mode=rwc");
        let p = ResultsUrl::parse("postgres://qa:pw@db/shaftcal").unwrap();
        assert_eq!(p.backend(), Backend::Postgres);
        assert_eq!(p.to_string(), "postgres://qa:***@db/shaftcal");
        assert!(format!("{p:?}").contains("***"));
        assert!(ResultsUrl::parse("mysql://x").is_err());
        assert!(ResultsUrl::parse("sqlite:").is_err());
        let d = ResultsUrl::sqlite_file(Path::new("/tmp/a?b/results.sqlite"));
        assert_eq!(d.sqlite_path(), Some(Path::new("/tmp/a?b/results.sqlite")));
        assert_eq!(
            d.as_secret_str(),
            "sqlite:/tmp/a%3Fb/results.sqlite?mode=rwc"
        );
    }
}
