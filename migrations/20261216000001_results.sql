-- shaftcal results database, version 1. Written for both back ends (SQLite and PostgreSQL):
-- TEXT, BIGINT and DOUBLE PRECISION only, natural keys, no serial columns. Times are UTC
-- RFC 3339 text (for people and tools) with the start also in Unix seconds (for ranges).

-- One row per finished run. `record_sha256` is the SHA-256 of the stored record: storing the
-- same run again changes nothing, a different record under the same run id is refused.
CREATE TABLE runs (
    run_id            TEXT PRIMARY KEY,
    unit_model        TEXT NOT NULL,
    unit_serial       TEXT NOT NULL,
    station           TEXT NOT NULL,
    operator          TEXT NOT NULL,
    backend           TEXT NOT NULL,
    software_version  TEXT NOT NULL,
    config_sha256     TEXT NOT NULL,
    config_path       TEXT NOT NULL,
    started_utc       TEXT NOT NULL,
    finished_utc      TEXT NOT NULL,
    started_unix      BIGINT NOT NULL,
    verdict           TEXT NOT NULL,
    stop_kind         TEXT NOT NULL,
    stop_reason       TEXT,
    log_path          TEXT,
    log_sha256        TEXT,
    compensation_toml TEXT,
    record_sha256     TEXT NOT NULL,
    stored_utc        TEXT NOT NULL
);
CREATE INDEX runs_by_unit ON runs (unit_serial, started_unix);
CREATE INDEX runs_by_start ON runs (started_unix);

-- Every requirement of a run with its measurement, limit and outcome.
CREATE TABLE requirements (
    run_id      TEXT NOT NULL REFERENCES runs (run_id),
    ordinal     BIGINT NOT NULL,
    req_id      TEXT NOT NULL,
    name        TEXT NOT NULL,
    step        TEXT NOT NULL,
    value       DOUBLE PRECISION,
    sigma       DOUBLE PRECISION,
    limit_value DOUBLE PRECISION NOT NULL,
    comparison  TEXT NOT NULL,
    unit        TEXT NOT NULL,
    outcome     TEXT NOT NULL,
    detail      TEXT NOT NULL,
    PRIMARY KEY (run_id, req_id)
);
CREATE INDEX requirements_by_id ON requirements (req_id);

-- Every estimate of a run (tilts, offsets, alignment) with its 1-sigma where known.
CREATE TABLE estimates (
    run_id TEXT NOT NULL REFERENCES runs (run_id),
    name   TEXT NOT NULL,
    value  DOUBLE PRECISION NOT NULL,
    sigma  DOUBLE PRECISION,
    unit   TEXT NOT NULL,
    PRIMARY KEY (run_id, name)
);
CREATE INDEX estimates_by_name ON estimates (name);

-- The instruments and drives of a run as they identified themselves.
CREATE TABLE devices (
    run_id   TEXT NOT NULL REFERENCES runs (run_id),
    kind     TEXT NOT NULL,
    name     TEXT NOT NULL,
    model    TEXT NOT NULL,
    serial   TEXT NOT NULL,
    firmware TEXT,
    port     TEXT,
    PRIMARY KEY (run_id, kind, name)
);
CREATE INDEX devices_by_serial ON devices (serial);

-- Each theodolite's own errors estimated from the run's two-face readings, arcsec.
CREATE TABLE instrument_errors (
    run_id               TEXT NOT NULL REFERENCES runs (run_id),
    instrument_serial    TEXT NOT NULL,
    instrument_name      TEXT NOT NULL,
    instrument_model     TEXT NOT NULL,
    face_pairs           BIGINT NOT NULL,
    collimation_as       DOUBLE PRECISION NOT NULL,
    collimation_sigma_as DOUBLE PRECISION,
    index_as             DOUBLE PRECISION NOT NULL,
    index_sigma_as       DOUBLE PRECISION,
    tilt_axis_as         DOUBLE PRECISION,
    tilt_axis_sigma_as   DOUBLE PRECISION,
    PRIMARY KEY (run_id, instrument_serial)
);
CREATE INDEX instrument_errors_by_serial ON instrument_errors (instrument_serial);
