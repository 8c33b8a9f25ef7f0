-- Run once by the postgres image on an empty data volume: one database for the Prefect
-- server, one for the trackdeg hotspot store, both owned by the compose user.
CREATE DATABASE prefect OWNER trackdeg;
CREATE DATABASE trackdeg_store OWNER trackdeg;
