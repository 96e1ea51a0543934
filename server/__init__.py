"""rollrace server: the store (SQLAlchemy), the services that own runs and jobs, the API routes
and the reports. The API app is `server.app.create_api`; the web UI is mounted one layer up
(`rollrace.app`)."""
