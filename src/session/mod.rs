//! Sessions and the session store.
