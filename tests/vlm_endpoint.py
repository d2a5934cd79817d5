"""A real local HTTP server that answers like an OpenAI-compatible chat-completions endpoint (tests only: a hosted
VLM cannot exist here)."""

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


class FakeEndpoint:
    """Serves queued behaviours, one per request: ok | malformed | wrong_order | slow | http500 | not_chat."""

    def __init__(self, good_answer: list):
        self.good = good_answer
        self.queue: list[str] = []
        self.requests: list[dict] = []
        endpoint = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                endpoint.requests.append(dict(path=self.path, body=body, auth=self.headers.get("Authorization")))
                mode = endpoint.queue.pop(0) if endpoint.queue else "ok"
                if mode == "slow":
                    time.sleep(1.5)
                if mode == "http500":
                    self.send_response(500)
                    self.end_headers()
                    self.wfile.write(b"internal error")
                    return
                content = {
                    "ok": "Here are the phases:\n```json\n" + json.dumps(endpoint.good) + "\n```",
                    "slow": json.dumps(endpoint.good),
                    "malformed": '[{"stage": "pre-contact", "start": 0, "end": 5,}',
                    "wrong_order": json.dumps(
                        [dict(p, stage="grasping") if i == 0 else p for i, p in enumerate(endpoint.good)]
                    ),
                }.get(mode)
                payload = {"choices": [{"message": {"role": "assistant", "content": content}}]}
                if mode == "not_chat":
                    payload = {"error": "no"}
                data = json.dumps(payload).encode()
                try:
                    self.send_response(200)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except BrokenPipeError:  # the client gave up waiting (the timeout case)
                    pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/v1"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self):
        self.server.shutdown()
