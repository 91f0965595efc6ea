// REST calls to the hydrotwin server. The sign-in cookie (HttpOnly) rides along on every
// request; errors come back as `{"error": {"kind", "message"}}` and are thrown as ApiError.

export class ApiError extends Error {
  constructor(status, kind, message) {
    super(message);
    this.status = status;
    this.kind = kind;
  }
}

/** `method` `path` with an optional JSON `body`; resolves with the JSON answer. */
export async function api(path, { method = 'GET', body } = {}) {
  // Live state: never from the browser's cache.
  const init = { method, headers: {}, credentials: 'same-origin', cache: 'no-store' };
  if (body !== undefined) {
    init.headers['content-type'] = 'application/json';
    init.body = JSON.stringify(body);
  }
  let response;
  try {
    response = await fetch(path, init);
  } catch (e) {
    throw new ApiError(0, 'network', `the server cannot be reached (${e.message})`);
  }
  const text = await response.text();
  let value = null;
  if (text) {
    try { value = JSON.parse(text); } catch { value = text; }
  }
  if (!response.ok) {
    const error = value && value.error ? value.error : { kind: 'http', message: `${response.status} ${response.statusText}` };
    throw new ApiError(response.status, error.kind, error.message);
  }
  return value;
}

/** What each role may do (mirrors the server's `allows`; the server decides). */
export const can = {
  estop: (role) => role !== 'anonymous',
  drive: (role) => role === 'operator',
  manage: (role) => role === 'trainer',
  audit: (role) => role !== 'anonymous',
  acknowledge: (role) => role === 'supervisor' || role === 'trainer',
};
