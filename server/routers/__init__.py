"""One router per resource; `server.app.create_app` includes each with one line."""
