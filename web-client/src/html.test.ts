import { describe, expect, it } from "vitest";
import { esc } from "./html";

describe("esc", () => {
  it("escapes every character that can end text or an attribute", () => {
    expect(esc(`<img src=x onerror="alert('x')">&`)).toBe("&lt;img src=x onerror=&quot;alert(&#39;x&#39;)&quot;&gt;&amp;");
  });
  it("leaves other text alone, numbers and booleans as text, nothing as empty", () => {
    expect(esc("Zoë — 3 < 4? no: 3 ≥ 4")).toBe("Zoë — 3 &lt; 4? no: 3 ≥ 4");
    expect(esc(12.5)).toBe("12.5");
    expect(esc(false)).toBe("false");
    expect(esc(null)).toBe("");
    expect(esc(undefined)).toBe("");
  });
  it("escapes an ampersand once, so entities in data stay visible as typed", () => {
    expect(esc("&lt;")).toBe("&amp;lt;");
  });
});
